"""The latent-representation ablation (paper table "latent representation ablation").

Modules: config (typed params), frames (the collected frames, decoded), lewm (the end-to-end LeWM
encoder trained from pixels), probe (pose-decodability probe and latent goal ranking), ablation
(`run_latent_ablation`: trains LeWM and scores every representation on one probe set).
"""
