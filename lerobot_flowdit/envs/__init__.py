"""MuJoCo navigation envs (scenes, embodiments, task suite, expert, LeRobot EnvConfig)."""
