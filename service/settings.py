"""The server's settings: `Settings`, read from the environment.

Each field is the environment variable ``CABLESPAN_<FIELD>`` (case-insensitive), e.g.
``CABLESPAN_DATA_DIR=/var/lib/cablespan`` or ``CABLESPAN_AUTH=off``. The caps and
defaults (every ``max_*``, ``min_*`` ...) are not declared here: they are the
``setting`` entries of `cablespan.geometry.limits.LIMITS`, the one table of every
limit and default (its name, default, range and doc become the field). The HTTP
parsers, the routes, the OpenAPI schemas, the middleware and the command line all
read the same object (``app.state.settings``, `get_settings`); tests build
``Settings(max_samples=3)`` directly.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from cablespan.geometry.limits import SETTINGS as LIMIT_SETTINGS
from cablespan.geometry.limits import Limit, limit
from pydantic import Field, create_model
from pydantic_settings import BaseSettings, SettingsConfigDict

# Defaults computed where the server starts (a None default in the table).
_DEFAULT_FACTORIES = {"workers": lambda: os.cpu_count() or 1}


class _SettingsBase(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CABLESPAN_", frozen=True, extra="ignore")


def _field(entry: Limit) -> tuple[Any, Any]:
    """The pydantic field of one setting of the table: its type, default, range, doc."""
    if entry.kind == "path":
        kind: Any = Path
    elif entry.kind == "flag":
        kind = bool
    elif entry.kind in ("text", "url"):
        kind = str
    elif entry.kind == "choice":
        kind = Literal[entry.choices]  # type: ignore[valid-type]
    else:
        kind = entry.python_type
    default = entry.default if entry.kind != "path" else Path(entry.default)
    if entry.name in _DEFAULT_FACTORIES:
        field = Field(
            default_factory=_DEFAULT_FACTORIES[entry.name],
            description=entry.doc,
            **entry.bounds(),
        )
    else:
        field = Field(default, description=entry.doc, **entry.bounds())
    return kind, field


def settings_class(table: tuple[Limit, ...] = LIMIT_SETTINGS) -> type[BaseSettings]:
    """The `Settings` class: one field per entry of `table` (the ``setting`` entries
    of `cablespan.geometry.limits.LIMITS`), in the table's order. Tests build one
    from a changed table to see a limit reach every place it is used."""
    return create_model(  # type: ignore[call-overload]
        "Settings",
        __base__=_SettingsBase,
        __module__=__name__,
        __doc__="Caps and defaults of the service (each one ``CABLESPAN_<NAME>``).",
        **{entry.name: _field(entry) for entry in table},
    )


Settings = settings_class()


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read once from the environment."""
    return Settings()


def default_settings() -> Settings:
    """The built-in defaults, ignoring the environment (for the published OpenAPI
    document, which must not depend on where it was generated)."""
    return Settings.model_construct()


def markdown_table() -> str:
    """The table of environment variables of docs/configuration.md
    (``python -m cablespan.service.settings``); docs/limits.md has the limits' ranges
    (`cablespan.geometry.limits.markdown_table`)."""
    defaults = default_settings()
    rows = ["| variable | default | meaning |", "|---|---|---|"]
    for name, field in Settings.model_fields.items():
        entry = limit(name)
        value = entry.default_text if entry.default is None else f"`{getattr(defaults, name)}`"
        if entry.default == "":
            value = entry.default_text if entry.default_text is not None else "empty"
        rows.append(f"| `CABLESPAN_{name.upper()}` | {value} | {field.description} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
