"""The simulated world, which knows nothing of who observes or judges it (design §2, §10): the scene arrays
that are its one interface to the sensors, labels and scoring (`scene`), geometry and paths, the road
layouts and DOS-Town's road network (`layout`, `town`), the actors and their registry (`actors`), the
triggers that start scripted actors and the behaviours that pace them to the ego (`triggers`,
`behaviours`), the traffic signals (`signals`), the vehicles' driver model (`drivers`), the ego's contacts
(`contacts`), and the `World` that composes them and keeps the clock and the ego (`world`)."""
