"""Pipelines of the scripted nav policies: LeRobot's defaults (nothing is normalised)."""

from __future__ import annotations

from lerobot.processor import make_default_pre_post_processors

from actionnav.nav_replay.configuration_nav_replay import NavReplayConfig


def make_nav_replay_pre_post_processors(config: NavReplayConfig, dataset_stats=None):
    return make_default_pre_post_processors(config, dataset_stats)
