"""Node parameters are declared once (a ``Params`` dataclass per node module) and every reader
uses that declaration: ``egoseek node params``, the launcher's checks, ``Node.params``."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from dataclasses import fields

import pytest

from egoseek.launch.fields import NODE_PACKAGE, node_modules
from egoseek.launch.ranges import parse_range
from egoseek.runtime import ParamError
from egoseek.runtime.node_params import param_infos

CAMERA = importlib.import_module(f"{NODE_PACKAGE}.camera")


def egoseek(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, timeout=60)  # fmt: skip


def test_every_node_declares_typed_documented_parameters():
    for name in node_modules():
        declared = importlib.import_module(f"{NODE_PACKAGE}.{name}").Params
        infos = param_infos(declared)  # raises on a default of the wrong type
        assert infos, name
        for info in infos:
            assert info.doc, f"{name}.{info.name} has no doc"
            if info.range is not None:
                parse_range(info.range)


def test_node_params_prints_each_field_with_type_default_range_and_doc():
    result = egoseek("node", "params", "camera")
    assert result.returncode == 0, result.stderr
    lines = {line.split()[0]: line for line in result.stdout.splitlines()[2:]}
    assert list(lines) == [f.name for f in fields(CAMERA.Params)]
    assert lines["body_radius"].split()[1:4] == ["float", "0.25", "(0,"]
    assert "collision" in lines["body_radius"]
    assert lines["image_size"].split()[1:4] == ["int", "84", "[8,"]
    as_json = json.loads(egoseek("node", "params", "camera", "--json").stdout)
    rate = next(p for p in as_json["params"] if p["name"] == "rate")
    assert rate == {"name": "rate", "type": "float", "default": 10.0, "range": "[0, inf)",
                    "doc": CAMERA.Params.__dataclass_fields__["rate"].metadata["doc"]}  # fmt: skip


def test_an_unknown_node_is_one_line_listing_the_nodes():
    result = egoseek("node", "params", "camra")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1, result.stderr
    assert "unknown node 'camra'" in result.stderr
    assert ", ".join(node_modules()) in result.stderr


def test_node_params_reads_the_declaration_and_refuses_an_undeclared_name(make_node):
    p = make_node("camera", params={"rate": 0, "body_radius": 0.3}).params(CAMERA.Params)
    assert (p.rate, p.body_radius, p.image_size) == (0.0, 0.3, 84)
    assert isinstance(p.rate, float)
    with pytest.raises(ParamError, match=r"unknown parameter\(s\) 'radius'; this node declares: "):
        make_node("camera2", params={"radius": 0.3}).params(CAMERA.Params)
