"""Strict configuration files: the machinery scenarios and sweeps share.

A configuration file is a TOML document validated against a tree of frozen
``msgspec.Struct`` types whose fields carry their description, bounds and unit
(:func:`diffmas.scenario.config.typeinfo.meta`). The modules:

* :mod:`.errors` -- :class:`~.errors.ConfigError` (file, key, value named) and how keys
  and values are written in messages;
* :mod:`.typeinfo` -- what the msgspec schema says about a key: its type, bounds, unit,
  and the words for them;
* :mod:`.strict` -- :class:`~.strict.StrictSchema`: unknown keys (with the nearest valid
  key suggested), msgspec errors translated to key, value, bound and unit, TOML reading;
* :mod:`.overrides` -- ``--set KEY=VALUE`` parsing and applying;
* :mod:`.keys_table` -- the key reference (rows and a Markdown table) built from a schema.

Import the modules themselves (this package imports none of them).
"""
