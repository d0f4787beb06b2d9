"""build_network: allow-listed names, checked keyword arguments, primitives only."""

from __future__ import annotations

import pytest

from ev2hands.model import Ev2HandsNet, LNESNet, build_network


def test_build_known_networks() -> None:
    net = build_network({"name": "ev2hands", "size": "small", "in_channels": 4, "attention": "none"})
    assert isinstance(net, Ev2HandsNet) and net.in_channels == 4 and net.attention_kind == "none"
    lnes = build_network({"name": "lnes", "size": "small", "rotation": "rot6d"})
    assert isinstance(lnes, LNESNet) and lnes.rotation == "rot6d"
    assert build_network({"name": "ev2hands", "size": "small", "reg_npoint": 16}).spec.reg_sa.npoint == 16


def test_unknown_name_lists_names() -> None:
    with pytest.raises(ValueError, match=r"unknown network name 'pointnet'.*\['ev2hands', 'lnes'\]"):
        build_network({"name": "pointnet"})
    with pytest.raises(ValueError, match="known networks"):
        build_network({"size": "small"})
    with pytest.raises(ValueError, match="_target_"):  # never instantiated from a target path
        build_network({"name": "ev2hands", "_target_": "os.system"})


def test_unknown_kwarg_is_named() -> None:
    with pytest.raises(ValueError, match=r"unknown argument 'widht' for network 'lnes'"):
        build_network({"name": "lnes", "widht": 8})
    with pytest.raises(ValueError, match="'attention'"):
        build_network({"name": "lnes", "attention": "none"})  # an Ev2HandsNet-only argument


def test_non_primitive_values_refused() -> None:
    with pytest.raises(ValueError, match="'size' must be a primitive"):
        build_network({"name": "ev2hands", "size": ["paper"]})
    with pytest.raises(ValueError, match="mapping"):
        build_network("ev2hands")  # type: ignore[arg-type]
