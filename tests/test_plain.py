"""mtlfd.plain.to_plain: the one config -> plain-data conversion every module uses."""

from __future__ import annotations

import json

from omegaconf import OmegaConf

from mtlfd.plain import to_plain


def test_omegaconf_nodes_are_resolved_into_plain_containers() -> None:
    cfg = OmegaConf.create({"a": 2, "b": "${a}", "c": [1, {"d": "${a}"}], "e": (3, 4)})
    plain = to_plain(cfg)
    assert plain == {"a": 2, "b": 2, "c": [1, {"d": 2}], "e": [3, 4]}
    assert type(plain) is dict and type(plain["c"]) is list and type(plain["c"][1]) is dict
    json.dumps(plain)  # JSON-plain


def test_mixed_dicts_tuples_and_nodes_are_converted_deeply() -> None:
    node = OmegaConf.create({"x": [1, 2]})
    plain = to_plain({1: node, "t": (node, "s"), "b": b"raw"})
    assert plain == {"1": {"x": [1, 2]}, "t": [{"x": [1, 2]}, "s"], "b": b"raw"}
    assert to_plain("text") == "text" and to_plain(None) is None
