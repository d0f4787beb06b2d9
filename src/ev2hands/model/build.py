"""``build_network``: a network from a plain config mapping, through an allow-list.

A checkpoint's hyper-parameters are untrusted input, so a network is never instantiated from a
``_target_`` path: ``config["name"]`` picks a class from :data:`NETWORKS`, the other keys must be that
class's constructor arguments, and every value must be a primitive (``None``, bool, int, float, str).
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

from torch import nn

__all__ = ["NETWORKS", "build_network"]


def _networks() -> dict[str, type[nn.Module]]:
    from ev2hands.model.ev2hands_net import Ev2HandsNet
    from ev2hands.model.lnes_net import LNESNet

    return {"ev2hands": Ev2HandsNet, "lnes": LNESNet}


NETWORKS = ("ev2hands", "lnes")
_PRIMITIVES = (type(None), bool, int, float, str)


def build_network(config: Mapping[str, Any]) -> nn.Module:
    """``{"name": "ev2hands" | "lnes", **kwargs}`` → the network.

    Raises ``ValueError`` for a missing or unknown name (listing the known ones), an unknown keyword
    (naming it and listing the accepted ones) or a non-primitive value.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"network config must be a mapping with a 'name' key, got {type(config).__name__}")
    kwargs = dict(config)
    name = kwargs.pop("name", None)
    classes = _networks()
    if name not in classes:
        raise ValueError(f"unknown network name {name!r}; known networks: {sorted(classes)}")
    cls = classes[name]
    params = inspect.signature(cls.__init__).parameters
    accepted = [p for p in params if p != "self"]
    for key, value in kwargs.items():
        if key not in accepted:
            raise ValueError(f"unknown argument {key!r} for network {name!r}; accepted: {accepted}")
        if not isinstance(value, _PRIMITIVES):
            raise ValueError(
                f"network argument {key!r} must be a primitive (None, bool, int, float, str), "
                f"got {type(value).__name__}"
            )
    return cls(**kwargs)
