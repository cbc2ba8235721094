"""Config fields that the nodes expose as ROS parameters.

A frozen config dataclass is the one source of each default. A field made with `setting()` also
carries what a node needs to declare it: a one-line description, a range or the allowed values,
and the parameter's name when it is not the field's (with the prefix the node gives). The nodes
declare their parameters from these (`GraphNode.declare_config`), `perimeter params` lists them,
and config/perimeter.yaml and docs/parameters.md are written from that list.
"""
from __future__ import annotations

import dataclasses
from typing import Any

SETTING = 'perimeter_setting'


@dataclasses.dataclass(frozen=True)
class Setting:
    """description: one line, with the unit; value_range: (lo, hi) of a number; choices: allowed
    values; name: the parameter's name (default: the field's); runtime: a change at runtime takes
    effect (read again on configure, or handled at once by the node); else it is read-only."""

    description: str
    value_range: tuple | None = None
    choices: tuple | None = None
    name: str | None = None
    runtime: bool = False


def setting(default: Any, description: str, value_range: tuple | None = None, *, choices: tuple | None = None,
            name: str | None = None, runtime: bool = False) -> Any:
    """A dataclass field with `default` that a node exposes as a parameter (see `Setting`)."""
    return dataclasses.field(default=default, metadata={SETTING: Setting(description, value_range, choices, name,
                                                                         runtime)})


def settings(config_cls: type) -> list[tuple[dataclasses.Field, Setting]]:
    """The fields of a config dataclass that are exposed as parameters, in declaration order."""
    return [(f, f.metadata[SETTING]) for f in dataclasses.fields(config_cls) if SETTING in f.metadata]
