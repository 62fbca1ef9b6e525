"""Stage II of Action Agent: the FlowDiT policy, the MuJoCo navigation envs and the dataset tools."""
