"""The 2D crowd simulator. Importing it registers the Gymnasium env "SocialNav-v0"."""
from gymnasium.envs.registration import register, registry

if "SocialNav-v0" not in registry:
    register(id="SocialNav-v0", entry_point="socialwm.sim.env:SocialNavEnv")
