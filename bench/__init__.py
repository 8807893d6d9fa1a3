"""The bench as a system: configuration, sessions, safety supervisor, MCAP recording, simulated devices."""
