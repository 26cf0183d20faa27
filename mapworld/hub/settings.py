"""Where releases come from and where downloads go (docs/pretrained.md).

A settings file, ``$MAPWORLD_HUB_CONFIG`` or else ``~/.config/mapworld/hub.yaml``, may set any of::

    release_url: https://host/mapworld/releases    # the project's release host, or a mirror of it
    sources:                                       # more release indexes, tried after it, in order
      - /data/mapworld_releases                    # a local release directory
      - https://my.host/releases                   # a static HTTP(S) host of such a directory
      - hf://my-org/mapworld-releases@<commit>     # a Hugging Face Hub repo at a revision
    cache_dir: ~/.cache/mapworld/hub
    offline: false

The environment overrides the file: ``MAPWORLD_RELEASE_URL``, ``MAPWORLD_RELEASES`` (sources
separated by commas, added after the file's), ``MAPWORLD_HUB_CACHE`` and ``MAPWORLD_OFFLINE=1``
(``HF_HUB_OFFLINE=1`` means offline too). Every source holds the layout ``mapworld release`` and
``mapworld export`` write: ``index.json`` and one folder of files per release.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

# The project's own release host. It has published no release yet, so there is none to name here;
# a mirror or a user's own host is set with ``release_url`` / MAPWORLD_RELEASE_URL.
PROJECT_RELEASE_URL: str | None = None

TRUE = ("1", "true", "yes", "on")


class HubSettingsError(ValueError):
    """A settings file or variable that cannot be used (names the file and the key)."""


@dataclass(frozen=True)
class HubSettings:
    sources: tuple[str, ...]  # release host first, then the other sources, in the order they are tried
    cache_dir: Path
    offline: bool


def settings_file() -> Path:
    return Path(os.environ.get("MAPWORLD_HUB_CONFIG") or Path.home() / ".config" / "mapworld" / "hub.yaml")


def _read_file(path: Path) -> dict:
    if not path.is_file():
        if "MAPWORLD_HUB_CONFIG" in os.environ:
            raise HubSettingsError(f"MAPWORLD_HUB_CONFIG={path}: no such file")
        return {}
    import yaml

    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise HubSettingsError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(data, dict):
        raise HubSettingsError(f"{path}: expected a mapping of release_url / sources / cache_dir / offline")
    unknown = sorted(set(data) - {"release_url", "sources", "cache_dir", "offline"})
    if unknown:
        raise HubSettingsError(f"{path}: unknown key {unknown[0]!r} (release_url, sources, cache_dir, offline)")
    if not isinstance(data.get("sources", []), list) or not all(isinstance(s, str) for s in data.get("sources", [])):
        raise HubSettingsError(f"{path}: sources must be a list of directories, URLs or hf:// repos")
    return data


def hub_settings() -> HubSettings:
    """The settings in force now (file, then environment)."""
    data = _read_file(settings_file())
    release_url = os.environ.get("MAPWORLD_RELEASE_URL") or data.get("release_url") or PROJECT_RELEASE_URL
    extra = [s.strip() for s in os.environ.get("MAPWORLD_RELEASES", "").split(",") if s.strip()]
    sources = tuple(dict.fromkeys([*([release_url] if release_url else []), *data.get("sources", []), *extra]))
    default_cache = Path(os.environ.get("MAPWORLD_CACHE") or Path.home() / ".cache" / "mapworld") / "hub"
    cache_dir = Path(os.environ.get("MAPWORLD_HUB_CACHE") or data.get("cache_dir") or default_cache).expanduser()
    offline = (os.environ.get("MAPWORLD_OFFLINE", "").lower() in TRUE or os.environ.get("HF_HUB_OFFLINE", "").lower()
               in TRUE or bool(data.get("offline", False)))
    return HubSettings(sources, cache_dir, offline)
