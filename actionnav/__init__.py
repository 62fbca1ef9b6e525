"""The ActionNav world: MuJoCo scenes, embodiments, task suites, the expert, metrics, the shared feature
schema, dataset builders and converters, and scripted reference policies.

It imports neither stage: Stage I (`stage1_agent`) and Stage II (`lerobot_flowdit`) both import it, and
`lerobot_policy_flowdit` (the module LeRobot's plugin discovery loads) registers all three with LeRobot.
"""
