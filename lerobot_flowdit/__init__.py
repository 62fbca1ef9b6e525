"""Stage II of Action Agent: the FlowDiT velocity policy (config, model, processors, encoders, caches, viz)."""
