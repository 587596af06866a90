# The paper's published numbers (Social-WM, social-wm.tex), typed in once, by table and row.
# Rates are percentages as printed in the paper; the reports convert them where needed.
# These are reference values measured in Habitat (Social-HM3D / Social-MP3D), never ours.
source: "Social-WM: Safety-Aware Latent World Models for Robot Social Navigation (paper source social-wm.tex)"

data:                      # section 4.2, implementation details
  train_scenes: 200
  train_episodes: 11676
  transitions: 463645
  blocked_fraction_pct: 18.1

main_results:              # Table "main results" (tab:main_results), position goal
  columns: [SR, SPL, PSC, H-Coll]
  social_hm3d:
    astar: [44.81, 43.99, 90.38, 54.80]
    orca: [37.44, 32.91, 92.23, 39.77]
    habitat_official: [38.99, 33.53, 90.37, 55.48]
    falcon: [56.26, 52.05, 89.76, 41.22]
    navthinker: [59.46, 55.00, 89.91, 39.09]
    social_wm: [63.77, 49.62, 94.37, 21.67]
  social_mp3d:
    astar: [45.67, 44.69, 91.97, 54.00]
    orca: [38.81, 34.65, 94.03, 39.86]
    habitat_official: [37.00, 31.76, 92.03, 52.33]
    falcon: [51.67, 45.54, 92.53, 40.67]
    navthinker: [47.33, 41.71, 93.68, 37.67]
    social_wm: [54.15, 44.32, 93.95, 23.34]

goal_settings:             # Table "goal settings" (tab:goal_ablation), Social-WM on Social-HM3D
  columns: [SR, SPL, PSC, H-Coll]
  final_image: [42.91, 27.07, 92.11, 26.26]
  image_subgoal: [59.52, 35.23, 93.16, 27.04]
  final_position: [63.77, 49.62, 94.37, 21.67]
  position_subgoal: [68.65, 58.72, 93.28, 22.09]

planners:                  # Table "planners" (tab:planner_ablation), image subgoal, Social-HM3D
  columns: [SR, SPL, PSC, H-Coll, latency_ms]
  MPC: [56.08, 32.72, 91.34, 31.33, 139]
  CVAE: [59.52, 35.23, 93.16, 27.04, 51]
  Diffusion Policy: [58.84, 40.15, 94.08, 31.49, 126]
  latency_device: "NVIDIA A5000"

realizable_id:             # Table "realizable-action learning" (tab:id_ablation), image subgoal, MPC planner
  columns: [SR, SPL, PSC, H-Coll]
  Latent WM: [51.33, 26.49, 90.26, 44.97]
  + Realizable ID: [53.08, 30.16, 90.34, 42.12]
  Social-WM: [56.08, 32.72, 91.34, 31.33]

residual:                  # Table "residual" (tab:residual_diag); 22,512 transitions of 584 held-out episodes
  columns: [blocked_resid, free_resid, auroc]
  all: [0.97, 0.26, 0.961]
  easy: [0.99, 0.09, 0.988]
  hard: [0.99, 0.10, 0.995]
  blocked_fraction: {all: 0.181, easy: 0.13, hard: 0.368}
  id_mae_free: 0.10

latent:                    # Table "latent representation" (tab:latent_ablation)
  columns: [R2_x, R2_y, R2_yaw, err_at_min_m, regret_m]
  LeWM-CLS: [-0.36, -0.00, 0.37, 0.659, 0.422]
  LeWM-Patch: [-0.41, 0.15, 0.58, 0.740, 0.503]
  DINOv2-CLS: [-0.10, 0.16, 0.31, 0.756, 0.520]
  DINOv2-Patch: [0.12, 0.29, 0.42, 0.320, 0.083]

efficiency:                # section "Efficiency and Latency"
  params_m: {social_wm: 58, lewm: 18, dinov2: 22, id_head: 2.4, cvae: 5}
  latency_ms: {CVAE: 51, Diffusion Policy: 126, MPC: 139}
  device: "NVIDIA A5000"
