"""``cablespan keys create [--tenant NAME] [--data-dir DIR]``: a new API key.

The key is printed as the last line of the output (so ``| tail -n 1`` captures it);
the lines before say which tenant and data directory it belongs to. Only the key's
SHA-256 is stored: the key cannot be shown again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_TENANT = "default"


def add_keys_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "keys",
        help="manage the API keys of the HTTP service",
        description="API keys: each key belongs to one tenant (created if new).",
    )
    actions = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    create = actions.add_parser(
        "create",
        help="create an API key and print it as the last line",
        description=(
            "Create an API key for a tenant (created if new) in the service's database and "
            "print it as the last line. Send it as 'Authorization: Bearer <key>'."
        ),
    )
    create.add_argument(
        "--tenant",
        default=DEFAULT_TENANT,
        help=f"tenant name (default {DEFAULT_TENANT!r}); the key sees only its tenant's data",
    )
    create.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="the service's data directory (default: CABLESPAN_DATA_DIR or the settings')",
    )
    create.set_defaults(run=run_create)


def run_create(args: argparse.Namespace) -> int:
    from cablespan.geometry.errors import InputError
    from cablespan.service.settings import get_settings
    from cablespan.service.store import Store

    name = args.tenant.strip()
    if not name:
        raise InputError("--tenant", "expected a non-empty tenant name")
    settings = get_settings()
    data_dir = args.data_dir if args.data_dir is not None else settings.data_dir
    store = Store(
        data_dir,
        busy_timeout_ms=int(settings.db_busy_timeout_s * 1000),
        database_url=settings.database_url,
    )
    try:
        tenant_id, key = store.create_api_key(name)
    finally:
        store.close()
    print(f"tenant {name} ({tenant_id}); database {store.backend.describe()}")
    print("API key (shown once; send it as 'Authorization: Bearer <key>'):")
    print(key)
    return 0
