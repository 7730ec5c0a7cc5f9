"""Write the service's OpenAPI document: ``python -m cablespan.service.http.openapi_export PATH``.

Deterministic: built from the default settings (not the environment), sorted keys,
two-space indent, UTF-8, trailing newline.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def openapi_text() -> str:
    from cablespan.service.http.app import create_app
    from cablespan.service.settings import default_settings

    doc = create_app(default_settings()).openapi()
    return json.dumps(doc, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m cablespan.service.http.openapi_export PATH", file=sys.stderr)
        return 2
    path = Path(args[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(openapi_text(), encoding="utf-8")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
