"""cablespan.service.designs: the stored form of a parsed device, span set content ids."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from cablespan.service.designs import decode_device, encode_device, span_set_id
from cablespan.service.documents import (
    default_device_dict,
    default_device_mesh,
    parse_device,
    spans_input,
)
from cablespan.service.settings import Settings


def same(a, b) -> bool:
    """Field-by-field identity of two parsed values (arrays bit for bit, same dtype)."""
    if isinstance(a, np.ndarray):
        return (
            isinstance(b, np.ndarray)
            and a.dtype == b.dtype
            and a.shape == b.shape
            and a.tobytes() == b.tobytes()
        )
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and a == b


def test_a_parsed_device_comes_back_field_for_field_from_its_stored_form():
    from cablespan.geometry.model.device import DEFAULT_LIMITS

    device = parse_device(default_device_dict(), default_device_mesh, DEFAULT_LIMITS, "d").device
    record, arrays = encode_device(device)
    rebuilt = decode_device(record, arrays)
    assert same(device, rebuilt)
    assert rebuilt.links[0].vertices.dtype == np.float64
    assert rebuilt is not device and rebuilt.links[0].hull_vertices.shape[1] == 3
    moved = dataclasses.replace(device, name="other")
    assert not same(device, decode_device(*encode_device(moved)))


def test_a_stored_record_builds_only_device_dataclasses():
    from cablespan.geometry.model.device import DEFAULT_LIMITS

    device = parse_device(default_device_dict(), default_device_mesh, DEFAULT_LIMITS, "d").device
    record, arrays = encode_device(device)
    record["$type"] = "Popen"
    with pytest.raises(ValueError, match="unknown type 'Popen'"):
        decode_device(record, arrays)


def test_span_set_ids_follow_the_content():
    settings = Settings(auth="off")
    base = spans_input({"method": "sampled", "samples": 3}, settings)
    same_content = spans_input({"samples": 3, "method": "sampled", "robot": None}, settings)
    assert span_set_id(base) == span_set_id(same_content)
    assert span_set_id(base) != span_set_id(
        spans_input({"method": "sampled", "samples": 4}, settings)
    )
    certified = spans_input({"tolerance_m": 1e-6}, settings)
    assert span_set_id(certified) != span_set_id(spans_input({"tolerance_m": 2e-6}, settings))
    budget = Settings(auth="off", enclosure_max_nodes=10)
    assert span_set_id(spans_input({}, budget)) == span_set_id(spans_input({}, settings))
