# Every knob of the pipeline, one section per stage. The `profiles` at the bottom override
# these base values: `test` (tiny, for `make test`), `default` (what `make all` runs on a
# 2-core CPU) and `paper` (the paper's scale and hyperparameters, for a GPU box).
# Keys and ranges are validated on load: a typo stops the run with the key's name.
# Each base value is its config dataclass's field default (tests/test_config.py keeps them equal);
# a field not listed here takes that default.

sim:                       # the 2D crowd simulator (docs/simulator.md)
  family: home             # home (stands for Social-HM3D) | transfer (stands for Social-MP3D)
  split: train             # stages pick the split they need; this is the env's default
  n_scenes: 200            # scene pool size per split for the env; collect sets its own below
  grid_res_m: 0.1          # occupancy / geodesic grid resolution
  appearance: uniform      # home look: uniform (one wall colour per corridor side, one floor) | distinct
                           # (per-room walls / floors, furniture kinds, door frames, windows, pictures)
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
    robot_awareness: 0.7    # humans' ORCA sees the robot as a disc of 0.7 x (robot radius + 0.2 m)
    robot_clearance_m: 0.57 # no human steps closer to the robot's centre (0.55 contact + 2 cm; 0 = off:
                            # pedestrians then walk into a robot that stands still)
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
  action_noise: 0.15       # Gaussian noise, fraction of each bound (wait and turn chunks: yaw only)
  calibration_episodes: 100  # eval-mode episodes for the A* / stand-still collision rates

encoder:                   # frozen pretrained visual encoder (docs/method.md)
  name: efficientnet_lite0 # efficientnet_lite0 (ships in a PyPI package) | dinov2_vits14 (local checkpoint)
  tokens: 16               # M, pooled patch tokens (a square number)
  image_size: 128
  variant: patch
  dinov2_checkpoint: checkpoints/dinov2_vits14_pretrain.pth
  device: auto
  runtime: torch           # on the CPU: torch (eager) | openvino (the backbone compiled, fp32, ~3x faster); CUDA runs torch

encode_cache:              # stage 02
  batch_size: 64
  num_threads: 0

world_model:               # the latent world model (paper section 3.3-3.4); base = the paper's
  tokens: 16               # M latent tokens per frame (cached tokens are pooled to M)
  dim: 384                 # D
  layers: 6
  heads: 6
  mlp_ratio: 4.0
  dropout: 0.0
  history_len: 8           # T
  horizon_len: 8           # H (open-loop training horizon and planning horizon)
  conditioning: adaln_zero # adaln_zero (LeWM) | concat (DINO-WM)
  action_emb_dim: 64
  id_hidden: 256
  id_token_dim: 32

train_wm:                  # stage 03
  variants: [latent_wm, social_wm]
  pretrain_epochs: 6       # trunk only (L_tf + L_ol + L_sig)
  joint_epochs: 4          # then each variant with its fresh ID head at lr x id_lr_mult
  windows_per_epoch: 0     # 0 = every training window once
  batch_size: 64
  lr: 0.0003
  id_lr_mult: 10.0
  weight_decay: 0.05
  warmup_frac: 0.05
  min_lr_frac: 0.05
  grad_clip: 1.0
  lambda_tf: 1.0
  lambda_ol: 1.0
  lambda_sig: 0.1
  lambda_id: 0.1
  lambda_id_imagined: 0.0
  id_imagined_detach: false # true: that term trains the ID head only, not the predictor (docs/method.md)
  lambda_act: 0.0          # action-contrastive term (ours; 0 = the paper's objective; docs/method.md)
  act_negatives: 4         # ... other windows' actions per window ...
  act_perturbed: 0         # ... and perturbed copies of its own (normalised units, std act_perturb_std)
  act_perturb_std: 0.5
  act_temperature: 0.05    # ... InfoNCE over squared errors at this fraction of the copy-last error
  sigreg_projections: 256
  sigreg_knots: 17
  sigreg_t_max: 3.0
  val_windows: 2000
  diag_max_episodes: 0
  diag_conflict_radius_m: 1.5
  diag_bootstrap: 500      # resamples (over episodes) of the residual AUROC's 95% interval
  diag_pedestrian_epochs: 4     # the pedestrian probe on the planner's latents (socialwm/wm/pedestrians.py; 0 = off)
  diag_pedestrian_frames: 60000 # ... fit on at most this many train frames (0 = all)
  seed: 0
  num_threads: 0
  device: auto
  max_train_minutes: 0.0   # per phase; 0 = no cap
  progress: true

cvae:                      # the CVAE trajectory proposer (paper section 3.5, eq. cvae); chunk length H and
                           # history T-1 come from world_model.horizon_len / history_len
  latent_dim: 16           # stochastic latent u, prior N(0, I)
  hidden: 512              # width of the condition / encoder / decoder MLPs
  layers: 3                # hidden layers per MLP
  dropout: 0.0

train_cvae:                # stage 04: trained on the frozen social_wm latents
  epochs: 20
  windows_per_epoch: 0     # 0 = every training context once
  batch_size: 256
  lr: 0.001
  weight_decay: 0.01
  warmup_frac: 0.05
  min_lr_frac: 0.05
  grad_clip: 1.0
  beta: 0.2                # KL weight; the L1 term is summed over the chunk's H x 3 normalised elements, so
                           # beta ~ the mean L1 residual per element makes the loss a Laplace-likelihood ELBO
  beta_warmup_frac: 0.0    # beta ramps up from 0 over this fraction of the steps (0 = constant)
  val_windows: 2000        # held-out contexts for the per-epoch val loss and the evaluation (0 = all)
  eval_k: 8                # candidates per context in the evaluation (paper K = 8)
  seed: 0
  num_threads: 0
  device: auto
  max_train_minutes: 0.0   # 0 = no cap
  progress: true

localiser:                 # Social-WM+'s image goals (ours): depth from RGB, placed on the map (docs/method.md)
  channels: [8, 16, 24, 32, 32]  # conv widths, each halving the height; one column per ray
  rays: 64                 # depth columns per view (the depth camera's row)
  input_height: 128
  max_depth_m: 10.0
  match_res_m: 0.05        # the walls' distance raster
  match_clip_m: 0.25       # a ray end's distance to the walls counts up to this
  yaw_bins: 72
  search_radius: 1.3       # x the node spacing around the node before
  prior_weight: 0.01       # pull toward one spacing ahead along the node before's heading [1 / m^2]
  refine_m: 0.025
  refine_deg: 1.5
  beam: 4                  # chains of node poses kept (1 = greedy)

train_localiser:           # stage 04, after the CVAE: the depth CNN on the collected frames
  epochs: 8
  windows_per_epoch: 32000 # frames per epoch
  batch_size: 128
  lr: 0.002
  weight_decay: 0.01
  val_windows: 2000
  max_train_frames: 80000  # every k-th frame, at most this many (held in RAM: 24 KB each)
  calibration_views: 400   # val views without pedestrians: the depth scale
  eval_episodes: 10        # val-scene routes localised for reports/<p>/localiser.md
  eval_spacing_m: 1.0      # their node spacing (eval.subgoal_spacing_m)
  seed: 0
  num_threads: 0
  device: auto
  max_train_minutes: 0.0
  progress: true

rl:                        # the learned baselines (docs/method.md "Learned baselines"); base = the released methods'
  depth_rays: 64           # one horizontal row of the depth camera over sim.camera.hfov_deg (our 2.5D world's depth image)
  depth_max_m: 10.0        # clipped and normalised to [0, 1], as the released 0-10 m depth
  frame_stack: 4           # scans stacked (1 s of motion) in place of the released 2-layer LSTM
  hidden: 512              # core width (the released LSTM's)
  layers: 2                # fully connected core layers
  rollout_steps: 128       # PPO steps per env per update
  epochs: 2
  minibatches: 2           # NavThinker's release: 8
  lr: 0.00025
  clip: 0.2
  entropy_coef: 0.01
  value_coef: 0.5
  max_grad_norm: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  aux_weight: 0.1          # Falcon's auxiliary heads (training only)
  aux_humans: 6            # humans the count / position heads cover (0..6)
  aux_future_points: 4     # next path points per human
  dyn_deter: 200           # NavThinker's dynamics model: GRU state
  dyn_stoch: 32            # Gaussian latent (the release: 30 x 32 discrete)
  dyn_buffer: 20000        # replay transitions
  dyn_warmup: 5000         # before its first update
  dyn_batches: 15          # batches per PPO update
  dyn_batch: 16            # sequences per batch
  dyn_seq: 50              # steps per sequence
  dyn_lr: 0.0003
  dyn_depth_weight: 0.05
  dyn_humans_weight: 1.0
  dyn_reward_weight: 1.0
  dyn_kl_weight: 0.1
  dyn_free_nats: 1.0
  deterministic: false     # evaluation samples its actions (seeded per episode), as habitat-baselines does

train_rl:                  # stage 05: trains the rows on the simulator (no earlier artifact)
  rows: [ppo_pointnav, falcon, navthinker]
  total_steps: 15000000    # env steps per row (the released runs: about 15M)
  envs: 8                  # in-process envs per row, stepped in lockstep
  scenes: 0                # home training scenes 0..N-1 (0 = collect.train_scenes, stage 01's pool)
  seed: 0
  workers: 0               # rows trained at once, one process each (0 = all rows)
  num_threads: 1           # torch threads per row process: the loop is bound by the env's Python
  max_train_minutes: 0.0   # wall-clock cap per row (0 = none); a capped row is kept, marked time-capped
  checkpoint_every: 20     # updates between resumable checkpoints
  progress: 10             # a log line every N updates (0 = none)

planner:                   # propose-imagine-evaluate-select (paper section 3.6)
  candidates: 8            # K chunks per step (H = world_model.horizon_len)
  tau: null                # admissibility threshold on c_safe; null = calibrated on validation chunks
  tau_rule: youden         # youden (max TPR - FPR, blocked vs free chunks) | free_quantile | blocked_recall
  tau_free_quantile: 0.9   # for free_quantile: share of free validation chunks kept admissible
  tau_blocked_recall: 0.9  # for blocked_recall: share of blocked validation chunks rejected
  calibration_chunks: 4000 # validation chunks scored to calibrate tau (0 = all)
  safety_metric: xy        # c_safe's residual: xy (paper eq. 7) | xy_whitened (axes scaled by the ID's predicted std)
  fallback: wait           # no admissible candidate: wait (stand still) | min_residual
  proposal_temperature: 1.0 # CVAE prior sampled as N(0, t^2 I); > 1 widens the candidates
  proposal_include_mean: true # candidate 0 = the prior's mode
  jpeg_roundtrip: true     # observations pass the collection's JPEG codec, as the cached frames did
  position_distance: euclidean # position goals' cost: euclidean (paper eq. 9) | geodesic (on the scene map, as A* plans)
  image_cost: cosine_max   # image goals' cost: cosine_max (paper eq. 10) | cosine_last | cosine_token_max | mse_last
  num_threads: 1           # torch threads per evaluation worker
  device: cpu
  rollout_runtime: torch   # the candidates' world-model rollout on the CPU: torch (eager) | openvino (compiled, fp32, ~2.2x at batch 1)

eval:                      # stages 06 / 07: closed loop, no keep-out gate (docs/metrics.md)
  episodes: 100            # fixed home test episodes (the stage-01 calibration's episodes)
  transfer_episodes: 100   # zero-shot transfer family, final_position (0 = skip)
  image_episodes: 0        # image goals (final_image, image_subgoal) on the first N home episodes (0 = all)
  methods: [social_wm, social_wm_plus, astar, orca, ppo_pointnav, falcon, navthinker]  # social_wm_plus: ours (recovery below)
  subgoal_spacing_m: 1.0   # topological-memory node spacing along the reference route
  seed: 0
  workers: 0               # 0 = one process per CPU core
  batch_episodes: 1        # episodes per process stepped in lockstep (batched encoder / world model; 1 = one at a time)
  plot_episodes: 4
  progress: true
  clearance_off: true      # also final_position (home) with sim.humans.robot_clearance_m 0: the report's pedestrian table
  recovery:                # the social_wm_plus row: Social-WM + yield, back-off, route replanning (ours; docs/method.md)
    window_steps: 40       # stuck: the geodesic distance to the goal dropped by < min_progress_m over this many steps
    min_progress_m: 0.3
    backoff_steps: 6       # then: move away from where it got stuck ...
    hold_steps: 4          # ... and stand still for whoever holds the passage
    replan: true           # a second detection within replan_radius_m: route around the passage ahead
    replan_radius_m: 1.0
    block_ahead_m: 0.8     # the blocked disc: this far ahead along the path ...
    block_radius_m: 0.5    # ... of this radius
    max_detour_m: 15.0     # a detour at most this much longer, else yield again
    detour_steps: 150      # steps the detour is followed
    primitives: true       # score the 5 fixed yield chunks (back off, step aside) beside the proposer's
    yield_move: primitives # those chunks: primitives (the fixed ones) | turn_and_walk (turn toward a free point beside or behind
                           #   the blocked way, then walk to it; see docs/method.md, "Social-WM+")
    yield_distance_m: 0.8  # turn_and_walk: how far from where it got stuck
    depth_guard: false     # refuse the candidates that walk into a pedestrian the depth camera saw (found against
                           #   the map's walls, remembered out of view; docs/method.md, "Social-WM+") ...
    guard_distance_m: 0.7  # ... within this centre distance (the collection's keep-out gate) ...
    guard_memory_steps: 8  # ... seen in the last this many steps ...
    guard_assoc_m: 0.6     # ... a detection this near a remembered one's predicted position is the same pedestrian
    personal_space_m: 0.0  # > 0: a robot that would stand with a pedestrian the depth camera saw within this distance
                           #   turns to look, then walks out of it (and near them takes no step outside its view;
                           #   docs/method.md, "Social-WM+"); 0 = it stands and waits
  # image-goal diagnostics (stage 07 -> eval_image/diagnostics.json; docs/metrics.md)
  diag_radii_m: [0.5, 1.0]         # closest-approach SR radii (the headline SR stays at sim.episode.success_radius_m)
  diag_landscape_episodes: 1       # routes whose goal + diag_landscape_nodes nodes get a cost landscape (0 = none)
  diag_landscape_nodes: 1          # intermediate nodes per route, spread along it
  diag_radius_m: 2.0               # landscape views within this distance of the node ...
  diag_step_m: 0.4                 # ... on this grid (free cells only)
  diag_yaws_deg: [-45.0, 0.0, 45.0]  # ... at the node's yaw + each offset
  diag_costs: [cosine_flat, cosine_token, mse]  # eq. 10 flattened cosine | mean per-token cosine | MSE (DINO-WM / LeWM)
  diag_spaces: [encoder, planner]  # frozen encoder tokens | the planner's latents (world-model projector)
  diag_states: 8                   # logged planning steps per image goal whose K candidates are ranked (0 = none)
  diag_route_states: 20            # on-route states whose fixed chunks each world model ranks (0 = none)
  diag_batch: 64                   # views per encoder batch
  diag_bootstrap: 1000             # resamples of the landscape's and rankings' intervals (SR rates: metrics.json's)

ablations:                 # stage 08 (paper sections 4.4-4.8); rows reuse stage 06 / 07 logs where the run is identical
  run: [goals, planners, realizable_id, latent]
  goal: image_subgoal      # goal setting of the planners and realizable_id ablations (the paper's)
  episodes: 0              # the first N of the goal's home test episodes (0 = all the main evaluation plays)
  cem:                     # MPC row: LeWM-style CEM over H x 3 chunks in normalised action space (LeWM: 300 / 30 / 30)
    samples: 300
    iterations: 30
    elites: 30
    init_std: 1.0
    min_std: 0.05
    momentum: 0.0
    warm_start: true       # start from the previous plan shifted by one step
    seed: 0
  # ours, not in `run`: `make ablation NAME=admission` swaps the admissibility rule (tau at each calibration rule,
  # every candidate admitted) and the fallback for this method on final_position (home), the first N episodes
  admission_method: social_wm   # social_wm | social_wm_plus
  admission_episodes: 0         # 0 = all eval.episodes

diffusion:                 # Diffusion Policy proposer (planners ablation): 1-D conditional UNet over H x 3 chunks
  channels: [64, 128]      # widths per UNet level
  kernel_size: 5
  n_groups: 8
  cond_dim: 256            # condition encoder (current latent + action history, as the CVAE's)
  cond_layers: 2
  time_emb_dim: 64
  train_steps: 100         # diffusion steps T
  beta_schedule: squaredcos
  prediction: epsilon
  inference_steps: 10      # deterministic DDIM steps at planning time
  clip_sample: true

train_diffusion:           # trained in stage 08 on the frozen social_wm latents, the CVAE's contexts
  epochs: 20
  windows_per_epoch: 0
  batch_size: 256
  lr: 0.001
  weight_decay: 0.0001
  warmup_frac: 0.05
  min_lr_frac: 0.05
  grad_clip: 1.0
  val_windows: 2000
  eval_k: 8
  seed: 0
  num_threads: 0
  device: auto
  max_train_minutes: 0.0
  progress: true

latent_ablation:           # latent-representation ablation: LeWM trained from pixels vs the frozen encoder (base = paper)
  lewm_variants: [cls, patch]  # LeWM-CLS / LeWM-Patch rows, each trained end to end from pixels with SIGReg
  image_size: 224
  patch_size: 14
  dim: 192                 # ViT-tiny
  depth: 12
  heads: 3
  mlp_ratio: 4.0
  latent_dim: 192
  projector_hidden: 2048
  tokens: 16               # patch readout pooled to M tokens
  predictor_depth: 6
  predictor_heads: 16
  history_len: 3
  action: nominal
  epochs: 10
  windows_per_epoch: 0
  batch_size: 128
  lr: 0.0005
  weight_decay: 0.001
  warmup_frac: 0.05
  min_lr_frac: 0.05
  grad_clip: 1.0
  lambda_sig: 0.09
  sigreg_projections: 1024
  sigreg_knots: 17
  sigreg_t_max: 3.0
  max_train_episodes: 0    # train episodes decoded into RAM (0 = all)
  max_train_minutes: 0.0   # per variant (0 = no cap)
  val_windows: 1000
  pair_gaps: [1, 2, 4]     # pose probe: frame pairs (i, i+g)
  probe_train_pairs: 4000
  probe_val_pairs: 2000
  pair_features: concat    # concat [z_i, z_j] (the paper: "the latent features of two frames") | diff | concat_diff
  probe_kernel: rbf        # kernel ridge (rbf) | linear ridge (a linear map of [z_i, z_j] cannot compare the frames)
  ridge_alphas: [0.001, 0.01, 0.1, 1.0, 10.0, 100.0, 1000.0, 10000.0, 100000.0, 1000000.0, 10000000.0]
  cv_folds: 5              # folds hold out whole train scenes
  goals: 300               # goal ranking: goal frames from the val split
  goal_candidates: 32
  candidate_source: episode  # episode: the goal's own val episode | scene: other val episodes of its scene
  candidate_min_gap: 3     # candidates at least this many steps from the goal frame
  bootstrap: 1000
  dinov2_image_size: 224   # DINOv2 rows only when encoder.dinov2_checkpoint exists
  encode_batch_size: 64
  seed: 0
  num_threads: 0
  device: auto
  progress: true

report:                    # stage 09: reports/<profile>/README.md
  videos: 3                # episode GIFs (top-down)
  video_fps: 8
  video_max_frames: 120
  video_size_px: 240
  figure_dpi: 90
  qualitative_examples: 2  # nominal vs realizable windows in the qualitative figure
  neighbour_pool_frames: 0 # val frames searched for the imagined latents' nearest neighbours (0 = all)

profiles:
  test:
    sim:
      appearance: distinct   # as the default profile, so that `make test` runs it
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
      runtime: openvino      # as the default profile, so that `make test` runs it
    encode_cache:
      batch_size: 16
    world_model: {tokens: 4, dim: 32, layers: 1, heads: 2, history_len: 3, horizon_len: 3, action_emb_dim: 16, id_hidden: 64, id_token_dim: 8}
    train_wm: {pretrain_epochs: 2, joint_epochs: 2, batch_size: 16, lr: 0.001, sigreg_projections: 32, val_windows: 200, diag_bootstrap: 20,
               diag_pedestrian_epochs: 1, progress: false}
    cvae: {latent_dim: 4, hidden: 32, layers: 1}
    train_cvae: {epochs: 2, batch_size: 32, val_windows: 100, eval_k: 4, progress: false}
    localiser: {channels: [8, 16], rays: 16, input_height: 32, yaw_bins: 24}
    train_localiser: {epochs: 1, windows_per_epoch: 64, batch_size: 16, val_windows: 32, calibration_views: 8,
                      eval_episodes: 1, progress: false}
    rl: {hidden: 32, rollout_steps: 32, dyn_deter: 16, dyn_stoch: 4, dyn_buffer: 400, dyn_warmup: 128, dyn_batches: 1,
         dyn_batch: 4, dyn_seq: 8}
    train_rl: {total_steps: 1024, envs: 4, scenes: 2, checkpoint_every: 4, progress: 0}
    planner: {candidates: 4, calibration_chunks: 200}
    eval: {episodes: 3, transfer_episodes: 2, image_episodes: 2, workers: 2, plot_episodes: 2, progress: false,
           diag_route_states: 3, recovery: {depth_guard: true}}
    ablations: {cem: {samples: 8, iterations: 2, elites: 2}}
    diffusion: {channels: [16, 32], n_groups: 4, cond_dim: 32, time_emb_dim: 16, train_steps: 20, inference_steps: 4}
    train_diffusion: {epochs: 1, batch_size: 32, val_windows: 50, eval_k: 4, progress: false}
    latent_ablation: {image_size: 32, patch_size: 8, dim: 16, depth: 1, heads: 2, latent_dim: 8, projector_hidden: 16,
                      tokens: 4, predictor_depth: 1, predictor_heads: 2, history_len: 2, epochs: 1, windows_per_epoch: 32,
                      batch_size: 16, sigreg_projections: 16, probe_train_pairs: 80, probe_val_pairs: 40, goals: 10,
                      goal_candidates: 6, cv_folds: 2, bootstrap: 50, dinov2_image_size: 28, progress: false}
    report: {videos: 1, video_max_frames: 12, video_size_px: 160, figure_dpi: 50, qualitative_examples: 1}
  default:   # scaled down for 2 CPU cores and a 25-minute training budget
    # homes that look different room by room, as Social-HM3D's scanned homes do: with the uniform look
    # (one wall colour per corridor side, one floor) 10% of the route nodes' nearest-view argmin lies
    # 0.5-4 m away (another room that looks the same); distinct: every argmin within 0.2 m
    # (the goal-cost landscape of stage 07, docs/metrics.md)
    sim: {appearance: distinct}
    encoder: {runtime: openvino}   # ~3x torch eager's images/s on 2 cores, equal within fp32 tolerance (docs/benchmarks.md)
    world_model: {tokens: 16, dim: 64, layers: 3, heads: 4, history_len: 4, horizon_len: 4}
    # lambda_id_imagined > 0 (not in the paper): the ID head also learns on imagined transitions, which the planner scores
    train_wm: {pretrain_epochs: 5, joint_epochs: 6, windows_per_epoch: 8000, lr: 0.001, lambda_id: 0.5, lambda_id_imagined: 0.5, sigreg_projections: 64, val_windows: 1000, max_train_minutes: 7.0}
    train_cvae: {epochs: 8, max_train_minutes: 4.0}   # base CVAE (2.9M parameters at M=16, D=64): ~3 min on 2 cores
    # Social-WM+'s goal localiser: ~0.2 s a step of 128 frames on 2 cores; 6 epochs of 32,000 frames (~5 min)
    train_localiser: {epochs: 6, max_train_minutes: 6.0}
    # learned baselines: the three rows at once on 2 cores, each capped at 25 min wall; 16 envs per row amortise the
    # network's per-step cost over the env steps; 4 epochs x 4 minibatches reuse each rollout more (CleanRL's)
    rl: {hidden: 256, epochs: 4, minibatches: 4, dyn_deter: 64, dyn_stoch: 16, dyn_warmup: 2000, dyn_batches: 2,
         dyn_seq: 16}
    train_rl: {total_steps: 1500000, envs: 16, max_train_minutes: 25.0}
    # the behaviour data's chunks hold one intent for 3-10 steps, so given the history the CVAE's
    # prior is peaked on "continue"; a warmer prior gives the planner real alternatives
    # xy_whitened: chunk-level AUROC of c_safe on validation 0.83 against 0.79 for the paper's plain xy norm
    # geodesic: our floorplans put walls between start and goal, where the paper's straight-line cost
    # stalls the 1 m chunks in a dead end (final_position: 36% timeouts with euclidean)
    # tau: the highest threshold that rejects 90% of the blocked validation chunks (Youden's point rejects 79%)
    # rollout on OpenVINO: a 1.4-1.5x faster planning step than eager, the same candidates (docs/benchmarks.md)
    planner: {proposal_temperature: 2.0, safety_metric: xy_whitened, position_distance: geodesic,
              tau_rule: blocked_recall, tau_blocked_recall: 0.9, rollout_runtime: openvino}
    # image goals on all 100 home test episodes
    # 16 episodes per worker in lockstep: 1.7x the per-episode runner's episode-steps/s at this model size
    # (8: 1.6x; the encoder and the world model are compute-bound on a CPU core, docs/benchmarks.md)
    # image-goal diagnostics: the cost landscape around the goal and 3 route nodes of 5 test routes on a
    # 0.2 m grid, the three-way candidate ranking at 100 logged planning steps per image goal, and the fixed
    # chunks at 100 on-route states (~20 s)
    # Social-WM+ yields by turning and walking to a free point beside or behind the blocked way: the fixed yield
    # primitives are never admissible on this world model (make ablation NAME=yield; docs/method.md, "Social-WM+");
    # its depth guard keeps it from walking into the pedestrians the world model's residual misses (home H-Coll
    # 1% against 5% without it, transfer 2% against 10%; make ablation NAME=yield pairs the two on home);
    # it gives way to a pedestrian within the metric's 1 m personal space instead of standing in it (PSC above A*'s
    # at the same H-Coll; docs/method.md, "Give way"; make ablation NAME=yield pairs it with standing)
    eval: {transfer_episodes: 50, image_episodes: 0, batch_episodes: 16, diag_landscape_episodes: 5,
           diag_landscape_nodes: 3, diag_step_m: 0.2, diag_states: 100, diag_route_states: 100,
           recovery: {yield_move: turn_and_walk, backoff_steps: 12, depth_guard: true, personal_space_m: 1.0}}
    # 10 episodes per closed-loop ablation row (the first 10 of the image goals'); CEM at 16 / 2 / 4 is ~3x the
    # CVAE's planning cost here (LeWM's 300 / 30 / 30 would take ~1 min per step on 2 cores)
    ablations: {episodes: 10, cem: {samples: 16, iterations: 2, elites: 4}}
    diffusion: {channels: [32, 64], cond_dim: 128, inference_steps: 8}   # 0.58M parameters
    train_diffusion: {epochs: 6, lr: 0.002, val_windows: 1000, max_train_minutes: 3.5}
    # LeWM at 64 px, ViT of 3 x 96: both variants ~5-6 min on 2 cores (the paper's ViT-tiny at 224 px is a GPU job)
    latent_ablation: {image_size: 64, patch_size: 8, dim: 96, depth: 3, heads: 4, latent_dim: 64, projector_hidden: 256,
                      predictor_depth: 2, predictor_heads: 4, epochs: 4, windows_per_epoch: 3200, batch_size: 64,
                      lr: 0.001, sigreg_projections: 128, max_train_episodes: 800, max_train_minutes: 3.5,
                      val_windows: 512, probe_train_pairs: 2000, cv_folds: 4, dinov2_image_size: 112}
  paper:
    sim:
      appearance: distinct   # Social-HM3D's homes look different room by room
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
    train_wm: {pretrain_epochs: 20, joint_epochs: 10, batch_size: 128, sigreg_projections: 1024}
    # base cvae at M=16, D=384, T=8, H=8: 5.5M parameters (paper: ~5M); K = 8 candidates as the planner's
    train_cvae: {epochs: 30, val_windows: 5000, eval_k: 8}
    diffusion: {channels: [128, 256], cond_dim: 512, time_emb_dim: 128}  # 9.5M parameters
    train_diffusion: {epochs: 30, lr: 0.0005, val_windows: 5000}
    latent_ablation: {lr: 0.00005}   # LeWM's
