"""How a drive is judged (design §3): the benchmark's rules, one class each, judged at every simulation
step and appending raw events (`criteria`); the route's metrics scored from those events, so that a saved
event list can be re-scored offline (`metrics`); and the training reward, whose infraction terms are the
same events (`rewards`). Scoring reads the simulation and is read by the envs, never the other way round."""
