"""LeRobot plugin entry point.

LeRobot's plugin discovery imports the module named exactly like the distribution; importing it
registers the `flowdit` policy, the `nav_replay` reference policies and the `actionnav` navigation env
with LeRobot's config registries (the three packages: `lerobot_flowdit`, `actionnav`, `stage1_agent`).
"""

import actionnav.envs  # noqa: F401  (registers EnvConfig "actionnav")
import actionnav.nav_replay.configuration_nav_replay  # noqa: F401  (registers "nav_replay")
import lerobot_flowdit.processor_flowdit  # noqa: F401  (registers the processor steps)
from lerobot_flowdit.configuration_flowdit import FlowDiTConfig  # registers PreTrainedConfig "flowdit"

__all__ = ["FlowDiTConfig"]
