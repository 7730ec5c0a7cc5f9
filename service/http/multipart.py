"""``multipart/form-data`` bodies: text fields and file fields, with the upload caps."""

from __future__ import annotations

from collections.abc import AsyncIterator
from dataclasses import dataclass, field

from cablespan.geometry.errors import InputError
from cablespan.service.documents import CASPR_FIELDS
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
