"""Scripted reference policies for lerobot-eval on the nav envs: expert replay and uniform random.

They bound what `--env.type=actionnav` can measure, through the very same `lerobot-eval` path a
learned policy takes:

    python -m actionnav.nav_replay --out outputs/policies/expert --mode expert
    lerobot-eval --policy.path=outputs/policies/expert --env.type=actionnav --env.expose_expert_action=true ...
"""
