"""Real-hand driver: wire protocol, safety supervisor, transport and emulator."""
