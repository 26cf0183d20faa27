"""mapworld: a PyTorch Lightning model zoo for end-to-end driving planners."""

from ._version import __version__  # noqa: F401


def __getattr__(name: str):
    # the registry imports torch and Lightning: load it on first use, not with every CLI call
    if name in ("list_models", "create_model"):
        from . import models

        return getattr(models, name)
    if name in ("load_pretrained", "list_pretrained", "get_pretrained_cfg"):
        from . import hub

        return getattr(hub, name)
    raise AttributeError(f"module 'mapworld' has no attribute {name!r}")
