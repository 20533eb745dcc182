"""Agents that drive the DOS scenarios without learning, and the data they produce: the privileged expert
(`experts.expert`), simple baselines (`experts.baselines`) and the dataset collector (`experts.dataset`).
Submodules are imported on demand, e.g. by the benchmark's agent registry."""
