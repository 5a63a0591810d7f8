"""The pipeline's stages: each module does one step of the work over a run folder."""
