"""Propose-imagine-evaluate-select planning in the world model's latent space (paper section 3.6)."""
