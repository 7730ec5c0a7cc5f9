"""``multipart/form-data`` bodies: text fields and file fields, with the upload caps."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

from cablespan.geometry.errors import InputError
from cablespan.service.documents import CASPR_FIELDS, parse_json
from starlette.datastructures import Headers, UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser


@dataclass
class Form:
    """The parts of a multipart body: text fields, and the bytes of file fields."""

    fields: dict[str, str] = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict)
    filenames: dict[str, str] = field(default_factory=dict)  # field -> the part's file name

    def pop(self, name: str) -> str | bytes | None:
        """Take the part `name` out of the form (a text or a file field), or None."""
        text = self.fields.pop(name, None)
        data = self.files.pop(name, None)
        return text if text is not None else data

    def pop_caspr(self) -> dict[str, str | bytes]:
        """Take the CASPR robot parts (``cables``, ``bodies``) out of the form."""
        parts = {name: self.pop(name) for name in CASPR_FIELDS}
        return {name: value for name, value in parts.items() if value is not None}


def is_multipart(headers: Headers) -> bool:
    return headers.get("content-type", "").startswith("multipart/form-data")


async def parse_form(headers: Headers, body: bytes, max_parts: int, max_part_bytes: int) -> Form:
    """Parse an already read (size-capped) multipart body; at most `max_parts` files
    and as many text fields. A malformed body is an InputError naming the body."""

    async def stream() -> AsyncIterator[bytes]:
        yield body

    parser = MultiPartParser(
        headers,
        stream(),
        max_files=max_parts,
        max_fields=max_parts,
        max_part_size=max_part_bytes,
    )
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise InputError("", f"malformed multipart/form-data body: {exc.message}") from None
    result = Form()
    try:
        for name, value in form.multi_items():
            if isinstance(value, UploadFile):
                result.files[name] = await value.read()
                if value.filename:
                    result.filenames[name] = value.filename
            else:
                result.fields[name] = value
    finally:
        await form.close()
    return result


@dataclass
class RequestForm:
    """A computing route's multipart body (``POST /v1/verify``, ``POST /v1/trajectory``):
    the ``request`` field's JSON (empty: every default), every other part as the mesh
    files that ``upload`` references name (a text part counts as a file: the
    published schema cannot tell them apart), the ``urdf`` part with the parts' file
    names (or None), and the CASPR robot parts ``cables`` and ``bodies``."""

    data: Any
    uploads: dict[str, bytes]
    urdf: tuple[str | bytes, dict[str, str]] | None
    caspr: dict[str, str | bytes]


async def request_form(
    headers: Headers, body: bytes, max_parts: int, max_part_bytes: int
) -> RequestForm:
    """The `RequestForm` of a multipart body; without a ``request`` field, a ``urdf``
    part is required (an InputError naming ``request`` otherwise)."""
    form = await parse_form(headers, body, max_parts, max_part_bytes)
    text = form.pop("request")
    urdf = form.pop("urdf")
    caspr = form.pop_caspr()
    uploads = {name: value.encode("utf-8") for name, value in form.fields.items()}
    uploads.update(form.files)
    if text is None and urdf is None:
        raise InputError("request", "is required: a form field holding the request JSON")
    data = parse_json(text, "request") if text else {}  # empty: every default
    return RequestForm(data, uploads, None if urdf is None else (urdf, form.filenames), caspr)
