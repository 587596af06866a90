"""Frozen pretrained visual encoders: frames (B,H,W,3) uint8 -> tokens (B, M, C).

Modules: config (typed params, imports no torch), base (FrozenEncoder), efficientnet_lite and dinov2
(the two encoders), registry (``make_encoder(EncoderConfig) -> FrozenEncoder``, the one way to build one).
"""
