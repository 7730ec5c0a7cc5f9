"""Every cap and default of the edge, in one place: `Settings`, read from the environment.

Each field is the environment variable ``CABLESPAN_<FIELD>`` (case-insensitive), e.g.
``CABLESPAN_DATA_DIR=/var/lib/cablespan`` or ``CABLESPAN_AUTH=off``. The HTTP parsers,
the routes, the OpenAPI schemas and the middleware all read the same object
(``app.state.settings``); tests build ``Settings(max_samples=3)`` directly. Core
defaults (tolerances, node budgets of the library) stay in `cablespan.geometry.options` and
`cablespan.geometry.tolerances`: this module only holds what one *request* to the server may cost.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

MIB = 1024 * 1024


class Settings(BaseSettings):
    """Caps and defaults of the service (each one ``CABLESPAN_<NAME>``)."""

    model_config = SettingsConfigDict(env_prefix="CABLESPAN_", frozen=True, extra="ignore")

    # ------------------------------------------------------------------ request size
    max_body_bytes: int = Field(
        50 * MIB, ge=1, description="Whole request body, JSON or multipart, counted on the stream."
    )
    max_uploads: int = Field(256, ge=1, description="Files (and fields) of one multipart body.")
    # ------------------------------------------------------------------ documents
    max_triangles: int = Field(200_000, ge=1, description="Triangles per mesh.")
    max_vertices: int = Field(1_000_000, ge=1, description="Vertices per mesh.")
    max_links: int = Field(64, ge=1, description="Links per device.")
    max_joints: int = Field(64, ge=1, description="Joints per device.")
    max_devices: int = Field(16, ge=1, description="Devices per verification.")
    max_keyframes: int = Field(10_000, ge=2, description="Keyframes of one keyframed sweep.")
    max_cables: int = Field(64, ge=1, description="Cables per robot.")
    max_magnitude: float = Field(
        1e9,
        gt=0,
        description="Largest absolute value of any number in a robot, workspace or device "
        "document, in its own unit (metres or millimetres, degrees, indices), and of decoded "
        "mesh coordinates: every derived length, area and volume stays finite.",
    )
    # ------------------------------------------------------------------ computation cost
    max_samples: int = Field(
        15, ge=1, description="Sampled spans: grid values per axis (15⁶ = 11.4 M poses)."
    )
    min_tolerance_m: float = Field(
        1e-9, gt=0, description="Smallest tolerance_m accepted (1 nm; far below CAD precision)."
    )
    enclosure_max_nodes: int = Field(
        1_000_000, ge=1, description="Certified enclosure budget, all cables together."
    )
    min_resolution_deg: float = Field(
        0.1,
        gt=0,
        description="Smallest resolution_deg and paving_resolution_deg (admissible ranges "
        "of revolute joints, the paving's angles).",
    )
    min_resolution_m: float = Field(
        1e-4,
        gt=0,
        description="Smallest resolution_m and paving_resolution_m (admissible ranges of "
        "prismatic joints, the paving's positions).",
    )
    max_paving_boxes: int = Field(
        512, ge=1, description="Sub-boxes (exact decisions) of one pair's workspace paving."
    )
    max_nodes: int = Field(
        200_000, ge=1, description="max_nodes and exact_max_nodes: nodes per (cable, link) pair."
    )
    max_time_limit_s: float = Field(
        120.0, gt=0, description="Largest time_limit_s: the whole request, spans included."
    )
    spans_time_limit_s: float = Field(
        60.0, gt=0, description="Time budget of one POST /v1/spans computation."
    )
    # ------------------------------------------------------------------ deployment
    data_dir: Path = Field(Path("cablespan-data"), description="Data directory (SQLite, blobs).")
    auth: Literal["on", "off"] = Field(
        "on", description="'off' only for local use without API keys."
    )
    workers: int = Field(
        default_factory=lambda: os.cpu_count() or 1, ge=1, description="Worker processes."
    )
    queue_size: int = Field(64, ge=1, description="Queued jobs before 503 + Retry-After.")
    prepared_cache_size: int = Field(
        32, ge=1, description="Prepared inputs and span sets each worker keeps (LRU)."
    )
    warm_workers: bool = Field(
        True, description="Each worker loads every compiled kernel before taking work."
    )
    inline_wait_s: float = Field(
        2.0, ge=0, description="How long POST /v1/verifications waits before answering 202."
    )
    per_tenant_concurrency: int = Field(
        4, ge=1, description="Running jobs per tenant before 429 + Retry-After."
    )
    db_busy_timeout_s: float = Field(
        10.0, gt=0, description="How long a database write waits for another writer's lock."
    )
    job_progress_interval_s: float = Field(
        0.25, gt=0, description="Least time between two progress writes of one job."
    )
    log_level: Literal["debug", "info", "warning", "error"] = Field(
        "info", description="Log level of the service."
    )


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings of this process, read once from the environment."""
    return Settings()


def default_settings() -> Settings:
    """The built-in defaults, ignoring the environment (for the published OpenAPI
    document, which must not depend on where it was generated)."""
    return Settings.model_construct()


def markdown_table() -> str:
    """The README's table of environment variables (``python -m cablespan.service.settings``)."""
    defaults = default_settings()
    rows = ["| variable | default | meaning |", "|---|---|---|"]
    for name, field in Settings.model_fields.items():
        value = "the number of cores" if name == "workers" else f"`{getattr(defaults, name)}`"
        rows.append(f"| `CABLESPAN_{name.upper()}` | {value} | {field.description} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())
