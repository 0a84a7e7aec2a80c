"""`python -m firmware_host params --json`: every config key, as the validator sees it, in
JSON that other tools build forms from; `params` shows no unit "1" for dimensionless keys."""

from __future__ import annotations

import dataclasses
import json
import typing

import pytest

from firmware_host import config
from firmware_host.bench_config import BenchConfig
from firmware_host.cli import main
from firmware_host.config import ConfigError


def _leaves(cls: type, prefix: str = "") -> dict[str, dataclasses.Field]:
    """Every key of the config tree and its field, walked independently of describe_json."""
    out: dict[str, dataclasses.Field] = {}
    types = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("section"):
            out |= _leaves(types[f.name], f"{prefix}{f.name}.")
        else:
            out[prefix + f.name] = f
    return out


def _params_json(capsys, *argv: str) -> dict[str, dict]:
    assert main(["params", "--json", *argv]) == 0
    text = capsys.readouterr().out

    def no_constants(name):  # NaN / Infinity are not JSON
        raise ValueError(f"non-JSON constant {name}")

    doc = json.loads(text, parse_constant=no_constants)
    return {k["key"]: k for k in doc["keys"]}


def test_params_json_has_every_key_with_the_validators_type_default_and_range(capsys):
    got = _params_json(capsys)
    fields = _leaves(BenchConfig)
    assert list(got) == list(fields)  # every key, in the table's order, nothing else
    for key, f in fields.items():
        k = got[key]
        assert k["default"] == f.default and k["doc"] == f.metadata["doc"], key
        assert type(f.default).__name__ == k["type"], key
        assert (k["min"], k["max"]) == (f.metadata["lo"], f.metadata["hi"]), key
        section, name = key.rsplit(".", 1)
        assert k["section"] == section
        # the validator takes the default back as it is, and refuses just past each bound
        assert config.build(BenchConfig, _nested(key, k["default"])) is not None
        for bound, step in ((k["min"], -1), (k["max"], +1)):
            if bound is not None:
                past = bound + step * max(1, abs(bound)) * (1 if k["type"] == "int" else 1e-3)
                with pytest.raises(ConfigError, match=key):
                    config.build(BenchConfig, _nested(key, _typed(k["type"], past)))
        if k["choices"]:
            assert k["default"] in k["choices"]
            with pytest.raises(ConfigError, match=key):
                config.build(BenchConfig, _nested(key, "no-such-choice"))
    assert got["run.rate_hz"] | {"doc": ""} == {
        "key": "run.rate_hz", "section": "run", "type": "float", "unit": "Hz", "default": 100.0,
        "min": 20.0, "max": 200.0, "choices": None, "doc": "",
    }  # fmt: skip
    assert got["run.path_scale"]["choices"] == ["fit", "mm"]
    assert got["tracker.bins"]["unit"] is None and got["tracker.bins"]["type"] == "int"


def _typed(typ: str, v: float):
    return int(v) if typ == "int" else float(v)


def _nested(key: str, value) -> dict:
    d: dict = {}
    node = d
    parts = key.split(".")
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return d


def test_params_json_with_a_config_gives_its_values(capsys):
    got = _params_json(capsys, "--config", "configs/sim.toml")
    cfg = config.load(BenchConfig, "configs/sim.toml")
    assert got["run.rate_hz"]["value"] == cfg.run.rate_hz
    assert got["sim.seed"]["value"] == cfg.sim.seed


def test_params_prints_no_unit_1_for_dimensionless_keys(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    assert "tracker.bins = 32  (int in [4, 256])  m:" in out
    assert " 1)" not in out and " -)" not in out
    assert "run.rate_hz = 100.0  (float in [20.0, 200.0] Hz)" in out
