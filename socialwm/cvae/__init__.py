"""CVAE trajectory proposer (paper section 3.5, eq. cvae): K goal-independent H-step action chunks.

    from socialwm.cvae.model import load_cvae
    cvae = load_cvae("artifacts/default/train_cvae/model.pt")
    z_t = wm.encode(tokens_t)                  # (B, M_c, C) frozen tokens of the current frame -> (B, M, D)
    chunks = cvae.sample(z_t, a_hist, k=8)     # a_hist (B, T-1, 3) past nominal actions -> (B, 8, H, 3)

Modules: config (typed params), model (CVAE, load_cvae; integrate_chunk comes from socialwm.kinematics), data
(training contexts from the caches), train (stage 04 training and the held-out evaluation).
"""
