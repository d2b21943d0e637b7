"""The strict-configuration machinery (diffmas/scenario/config/) on a schema of its own, not a scenario's."""

from __future__ import annotations

from typing import Annotated

import msgspec
import pytest

from diffmas.scenario.config.errors import NOVALUE, ConfigError, fmt_value, key_text
from diffmas.scenario.config.keys_table import schema_markdown, schema_rows
from diffmas.scenario.config.overrides import SET, apply_overrides, blame
from diffmas.scenario.config.strict import StrictSchema, read_toml
from diffmas.scenario.config.typeinfo import meta


class Pump(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    flow: Annotated[float, meta("flow rate", "l/s", gt=0)] = 1.0
    label: Annotated[str | None, meta("a name")] = None


class Plant(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    name: Annotated[str, meta("plant name", min_length=1)]
    pumps: Annotated[tuple[Pump, ...], meta("the pumps ([[pumps]] tables)")] = ()
    level: Annotated[int, meta("fill level", "%", ge=0, le=100)] = 50


class PlantError(ConfigError):
    pass


def _hint(name: str, table: tuple) -> str | None:
    return "volume is not a plant key; set level" if name == "volume" else None


SCHEMA = StrictSchema(Plant, PlantError, hint=_hint)


def _err(raw: dict) -> PlantError:
    with pytest.raises(PlantError) as info:
        SCHEMA.convert(raw, "p.toml")
    assert isinstance(info.value, ConfigError)
    return info.value


def test_unknown_keys_suggest_in_order():
    assert str(_err({"name": "x", "levle": 3})) == "p.toml: unknown key levle; did you mean level?"
    assert str(_err({"name": "x", "volume": 3})) == "p.toml: unknown key volume; volume is not a plant key; set level"
    e = _err({"name": "x", "flow": 2.0})
    assert (e.key, e.value, e.path) == ("flow", 2.0, ("flow",))
    assert str(e) == "p.toml: unknown key flow; did you mean pumps[0].flow?"
    assert str(_err({"name": "x", "zzz": 1})) == "p.toml: unknown key zzz; valid keys here: name, pumps, level"
    assert str(_err({"name": "x", "pumps": [{}, {"flwo": 1}]})) == \
        "p.toml: unknown key pumps[1].flwo; did you mean pumps[1].flow?"


def test_msgspec_errors_name_key_value_bound_and_unit():
    assert str(_err({})) == "p.toml: name: required key is missing; expected a non-empty string"
    assert str(_err({"name": "x", "level": 101})) == "p.toml: level = 101: must be in [0, 100] (%)"
    assert str(_err({"name": "x", "pumps": [{"flow": 0.0}]})) == "p.toml: pumps[0].flow = 0.0: must be > 0 (l/s)"
    assert str(_err({"name": "x", "level": "full"})) == \
        'p.toml: level = "full": expected an integer in [0, 100] (%), got a string'
    assert SCHEMA.convert({"name": "x", "pumps": [{"flow": 2}]}) == Plant(name="x", pumps=(Pump(flow=2.0),))


def test_overrides_and_blame():
    raw: dict = {"name": "x", "pumps": [{"flow": 1.0}]}
    origins: dict = {}
    apply_overrides(SCHEMA, raw, ["pumps[0].flow=-2", "level=7"], origins)
    assert raw == {"name": "x", "pumps": [{"flow": -2}], "level": 7} and set(origins.values()) == {SET}
    err = _err(raw)
    assert blame(err, origins, "p.toml") == SET and str(err.with_file(SET)).startswith("--set: pumps[0].flow = -2")
    with pytest.raises(PlantError, match=r"^--set: unknown key levl; did you mean level\?$"):
        apply_overrides(SCHEMA, raw, ["levl=1"], {})
    with pytest.raises(PlantError, match=r"^--set: pumps\[3\]: pumps has 1 entry$"):
        apply_overrides(SCHEMA, raw, ["pumps[3].flow=1"], {})


def test_errors_pickle_and_keep_their_class(tmp_path):
    import pickle

    e = PlantError.at(("pumps", 0, "flow"), NOVALUE, "not set", "p.toml")
    again = pickle.loads(pickle.dumps(e))
    assert type(again) is PlantError and str(again) == str(e) == "p.toml: pumps[0].flow: not set"
    assert again.value is None and again.path == ("pumps", 0, "flow")
    assert key_text(("a", 2, "b")) == "a[2].b" and fmt_value([True, "s", float("inf")]) == '[true, "s", inf]'
    with pytest.raises(PlantError, match="cannot read plant file"):
        read_toml(tmp_path / "missing.toml", PlantError, "plant file")


def test_keys_table_comes_from_the_schema():
    rows = {r["key"]: r for r in schema_rows(SCHEMA.info)}
    assert list(rows) == ["name", "pumps", "pumps[].flow", "pumps[].label", "level"]
    assert rows["level"] == {"key": "level", "type": "integer", "default": "50", "range": "in [0, 100]", "unit": "%",
                             "meaning": "fill level"}
    assert rows["pumps[].flow"]["unit"] == "l/s" and rows["name"]["default"] == "required"
    assert schema_markdown(SCHEMA.info).splitlines()[0] == "| key | type | default | range | unit | meaning |"
