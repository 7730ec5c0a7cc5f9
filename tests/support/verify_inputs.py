"""Verification inputs built as the command line builds them (the request body through
the request model and the parsers): the stabilizer on CoGiRo, and the shipped arm
(examples/arm/arm.urdf) on the demo robot and workspace of docs/cli.md's examples."""

from __future__ import annotations

import json
from pathlib import Path

from cablespan.service.documents import (
    default_device_dict,
    default_device_mesh,
    directory_resolver,
)
from cablespan.service.settings import Settings, get_settings
from cablespan.service.verify_input import MeshSources, request_input

from support.doc_examples import files

ARM = Path(__file__).resolve().parents[2] / "examples" / "arm" / "arm.urdf"


def stabilizer_input(settings: Settings | None = None, **options):
    """The `VerifyInput` of the stabilizer on CoGiRo with these body options, under
    ``settings`` (default: this machine's)."""
    body = {"devices": [default_device_dict()], **options}
    settings = settings if settings is not None else get_settings()
    return request_input(body, settings, MeshSources(default_device_mesh))


def arm_input(settings: Settings | None = None, **options):
    """The `VerifyInput` of the shipped arm on docs/cli.md's robot.json and
    workspace.json with these body options, under ``settings``."""
    documents = files()
    body = {
        "robot": json.loads(documents["robot.json"][0]),
        "workspace": json.loads(documents["workspace.json"][0]),
        **options,
    }
    resolve = directory_resolver(ARM.parent)
    sources = MeshSources(resolve, ARM.read_text(encoding="utf-8"), resolve, str(ARM))
    settings = settings if settings is not None else get_settings()
    return request_input(body, settings, sources)
