"""Pretrained releases: export, registry, verified download and loading (docs/pretrained.md)."""

from .download import download_release, fetch_file
from .load import load_pretrained
from .pretrained import (
    HubError,
    IntegrityError,
    OfflineError,
    PretrainedCfg,
    ReleaseMismatch,
    SourceError,
    UnknownRelease,
    get_pretrained_cfg,
    list_pretrained,
)
from .release import export_release, release_leaderboard
from .settings import HubSettings, hub_settings

__all__ = ["HubError", "HubSettings", "IntegrityError", "OfflineError", "PretrainedCfg", "ReleaseMismatch",
           "SourceError", "UnknownRelease", "download_release", "export_release", "fetch_file",
           "get_pretrained_cfg", "hub_settings", "list_pretrained", "load_pretrained", "release_leaderboard"]
