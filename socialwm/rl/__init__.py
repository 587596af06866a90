"""The paper's learned baselines, reduced to our simulator: Habitat-official PPO (`ppo_pointnav`), Falcon and
NavThinker, trained by stage 05 (`train_rl`) with one compact PPO and evaluated by the one episode runner
(docs/method.md, "Learned baselines")."""
