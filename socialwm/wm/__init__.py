"""Safety-aware latent world model with realizable inverse dynamics (paper section 3.3-3.4).

    from socialwm.wm.model import load_world_model
    wm = load_world_model("artifacts/default/train_wm/social_wm/model.pt")
    z = wm.encode(tokens)                          # (B, T, M_c, C) frozen tokens -> (B, T, M, D)
    z_future = wm.rollout(z_ctx, a_ctx, a_future)  # (B, Tc, M, D), (B, Tc-1, 3), (B, H, 3) -> (B, H, M, D)
    c_safe = wm.residual(a, z_t, z_next)           # (..., 3), (..., M, D) x 2 -> (...,)

Modules: config (typed params), model (projector, predictor, ID head, WorldModel), sigreg,
data (windows from the caches), train (stage 03 training), diagnostic (Table "residual").
"""
