"""PoseFiLM-SDF: the model, its training pipeline, the method and its exports."""
