"""Agents that drive the DOS scenarios without learning: the privileged expert (`experts.expert`) and simple
baselines (`experts.baselines`). Each module is imported on demand by the benchmark's agent registry."""
