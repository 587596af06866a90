# Every knob of the pipeline, one section per stage. The `profiles` at the bottom override
# these base values: `test` (tiny, for `make test`), `default` (what `make all` runs on a
# 2-core CPU) and `paper` (the paper's scale and hyperparameters, for a GPU box).
# Keys and ranges are validated on load: a typo stops the run with the key's name.

sim:                       # the 2D crowd simulator (SPEC section 3)
  family: home             # home (stands for Social-HM3D) | transfer (stands for Social-MP3D)
  split: train             # stages pick the split they need; this is the env's default
  n_scenes: 200            # scene pool size per split for the env; collect sets its own below
  grid_res_m: 0.1          # occupancy / geodesic grid resolution
  camera:
    width: 128
    height: 128
    hfov_deg: 90.0
    camera_height_m: 1.0
    wall_height_m: 2.5
    human_height_m: 1.75
    max_depth_m: 20.0
  robot:
    radius_m: 0.25
    fwd_min_m: -0.1
    fwd_max_m: 0.25
    lat_max_m: 0.1
    yaw_max_rad: 0.35
    step_s: 0.25
  humans:
    radius_m: 0.3
    speed_m_per_step: 0.25  # x U(1 - speed_jitter, 1 + speed_jitter)
    speed_jitter: 0.2
    min_count: 0
    max_count: 6
    transfer_max_count: 8
  episode:
    geodesic_min_m: 3.0
    geodesic_max_m: 12.0
    max_steps: 500
    success_radius_m: 0.2
    collision_dist_m: 0.55
    personal_space_m: 1.0
  gate:
    distance_m: 0.7        # keep-out gate, centre to centre (collection only)

collect:                   # stage 01 (paper section 4.2)
  train_episodes: 1500
  val_episodes: 200
  train_scenes: 40
  val_scenes: 10
  max_steps: 45            # collection episode length cap (paper: ~40 transitions per episode)
  episodes_per_shard: 50
  workers: 0               # 0 = one process per CPU core
  jpeg_quality: 95
  seed: 0
  p_proceed: 0.45          # behaviour-policy chunk intents (normalised)
  p_turn: 0.1
  p_wait: 0.2
  p_bypass: 0.2
  p_toward_human: 0.05
  chunk_min_steps: 3
  chunk_max_steps: 10
  action_noise: 0.15
  calibration_episodes: 100  # eval-mode episodes for the A* / stand-still collision rates

encoder:                   # frozen pretrained visual encoder (SPEC section 5)
  name: efficientnet_lite0 # efficientnet_lite0 (ships in a PyPI package) | dinov2_vits14 (local checkpoint)
  tokens: 16               # M, pooled patch tokens (a square number)
  image_size: 128
  variant: patch
  dinov2_checkpoint: checkpoints/dinov2_vits14_pretrain.pth
  device: auto

encode_cache:              # stage 02
  batch_size: 64
  num_threads: 0

profiles:
  test:
    sim:
      n_scenes: 4
      camera: {width: 48, height: 48}
      episode: {max_steps: 80}
    collect:
      train_episodes: 6
      val_episodes: 4
      train_scenes: 2
      val_scenes: 2
      max_steps: 20
      episodes_per_shard: 3
      calibration_episodes: 3
    encoder:
      image_size: 64
    encode_cache:
      batch_size: 16
  default: {}
  paper:
    sim:
      camera: {width: 224, height: 224}
    collect:
      train_episodes: 11676
      val_episodes: 1000
      train_scenes: 200
      val_scenes: 20
      max_steps: 45
      episodes_per_shard: 100
      calibration_episodes: 300
    encoder:
      name: dinov2_vits14
      image_size: 224
