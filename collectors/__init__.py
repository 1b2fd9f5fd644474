"""Online safe multi-agent RL that produces MOSDB data: MAPPO-Lagrangian and MACPO (docs/collectors.md)."""
