"""What is read off a run: probes (jittable functions of the state: wall pressure, water
level, front), the mixing and entrapped-air measures, and the metrics against the
experiments' data. Outside the physics, as DualSPHysics keeps its measure tools."""
