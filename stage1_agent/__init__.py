"""Stage I of Action Agent: the agentic loop that imagines and validates a reference video."""
