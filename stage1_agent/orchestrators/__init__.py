"""Orchestrator backends: choose the next refinement of the prompt or pipeline."""
