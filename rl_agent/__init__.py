"""Reinforcement learning on DOS: `dos-rl` (`rl_agent.train`) trains a stable-baselines3 agent on the
procedural variants with a chosen observation type and reward; `dos-bench --agent ppo-kinematics` runs the
shipped model (`rl_agent/weights/ppo_kinematics.zip`, beside its `ppo_kinematics.json`)."""
