"""Diffusion Policy trajectory proposer (the planners ablation): K goal-independent H-step action chunks.

    from socialwm.diffusion.model import DiffusionProposer, load_diffusion
    policy = load_diffusion("artifacts/default/<stage>/model.pt")
    chunks = policy.sample(z_t, a_hist, k=8)      # z_t (B, M, D), a_hist (B, T-1, 3) physical -> (B, 8, H, 3)
    proposer = DiffusionProposer(policy, wm.cfg.history_len)   # what SocialWMPolicy calls

Modules: config (typed params), model (the 1-D conditional UNet, the noise schedule, the DDIM sampler,
save / load_diffusion, DiffusionProposer), train (training on the CVAE's contexts and the held-out evaluation).
"""
