"""The checkpoints shipped with the learned planners (``diffusion.safetensors``, ``logoplanner.safetensors``);
see docs/planners.md for how they were trained."""
