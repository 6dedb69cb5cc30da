"""Input and output: the scene file (config: schema, validation, defaults; spec: the typed
run spec), the particles built from it (scene), the run directory's files (output,
checkpoint), the experiments' data (data, with the files in data/) and the figures
(plots)."""
