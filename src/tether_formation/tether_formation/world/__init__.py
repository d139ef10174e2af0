"""The simulated world: truth model, tension lag, link faults and the simulator run protocol."""
