"""The simulated world, which knows nothing of who observes or judges it (design §2, §10): the scene arrays
that are its one interface to the sensors, labels and scoring (`scene`), geometry and paths, the road
layouts and DOS-Town's road network (`layout`, `town`), the `World` with its actors, signals and drivers
(`world`), and the behaviours that pace scripted actors to the ego (`behaviours`)."""
