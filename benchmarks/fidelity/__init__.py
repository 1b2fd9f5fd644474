"""Fidelity checks of MOSDB's tasks against the stack Safety-Gymnasium 1.0.0 ran on."""
