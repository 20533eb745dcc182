"""ReasonNet modules: perception, temporal reasoning, global reasoning and the top-level model."""
