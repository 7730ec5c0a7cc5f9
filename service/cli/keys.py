"""``cablespan keys create | list | revoke | rotate``: the API keys of the HTTP service.

They work on the service's database directly (the SQLite file of ``--data-dir`` or
``CABLESPAN_DATA_DIR``, or the PostgreSQL database of ``CABLESPAN_DATABASE_URL``),
which every replica reads on every request: a revocation holds everywhere at once.

- ``create [--tenant NAME] [--scope S ...] [--expires-in DAYS | --expires-at DATE]``:
  a new key, printed as the last line of the output (so ``| tail -n 1`` captures it);
  the lines before say which tenant, scopes, expiry and database it belongs to. Only
  the key's SHA-256 is stored: the key cannot be shown again.
- ``list [--tenant NAME] [--json]``: every key's id (``cs_<prefix>``, the public part
  of the key), tenant, scopes, creation, expiry, last use and state; never a secret.
- ``revoke ID``: the key is refused (401) from the next request on.
- ``rotate ID [--overlap HOURS] [--expires-in DAYS | --expires-at DATE]``: a new key of
  the same tenant and scopes, printed as the last line; the old one keeps working for
  the overlap (default `DEFAULT_OVERLAP_HOURS`), then expires.
"""

from __future__ import annotations

import argparse
import json
import math
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

DEFAULT_TENANT = "default"
DEFAULT_OVERLAP_HOURS = 24.0  # rotate: how long the old key keeps working
MAX_DAYS = 36_525  # about a century: a longer expiry is a typing error
MAX_OVERLAP_HOURS = 24 * 366


def add_keys_command(subparsers: argparse._SubParsersAction) -> None:
    from cablespan.service.scopes import DEFAULT_SCOPES, SCOPES

    parser = subparsers.add_parser(
        "keys",
        help="manage the API keys of the HTTP service",
        description=(
            "API keys: each key belongs to one tenant (created if new) and has scopes "
            f"({', '.join(SCOPES)}). Works on the service's database directly."
        ),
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
        "--scope",
        action="append",
        default=[],
        metavar="SCOPE",
        help=(
            f"what the key may do, repeated or comma-separated: {', '.join(SCOPES)} "
            "(read: GET the tenant's resources; verify: read, and compute, create, cancel; "
            "admin: every scope; metrics: GET /metrics only). Default: "
            f"{', '.join(DEFAULT_SCOPES)} (what every key could do before scopes)"
        ),
    )
    _expiry_arguments(create, "the key")
    _data_dir_argument(create)
    create.set_defaults(run=run_create)

    listing = actions.add_parser(
        "list",
        help="list the API keys (never their secrets)",
        description=(
            "List every API key: its id (cs_<prefix>, the public part of the key), tenant, "
            "scopes, creation, expiry, last use and state (active, expired or revoked). "
            "The secrets are not stored and never shown."
        ),
    )
    listing.add_argument("--tenant", default=None, help="only this tenant's keys")
    listing.add_argument("--json", action="store_true", help="one JSON array on stdout")
    _data_dir_argument(listing)
    listing.set_defaults(run=run_list)

    revoke = actions.add_parser(
        "revoke",
        help="revoke an API key now",
        description=(
            "Revoke an API key: every replica refuses it (401) from its next request on. "
            "Revoking a revoked key changes nothing."
        ),
    )
    revoke.add_argument("id", metavar="ID", help="the key's id, cs_<prefix> (see keys list)")
    _data_dir_argument(revoke)
    revoke.set_defaults(run=run_revoke)

    rotate = actions.add_parser(
        "rotate",
        help="replace an API key by a new one, printed as the last line",
        description=(
            "Issue a new key with the same tenant and scopes as the key ID and print it as "
            "the last line; the old key keeps working for --overlap hours (or until its "
            "own expiry, if sooner), then expires."
        ),
    )
    rotate.add_argument("id", metavar="ID", help="the key's id, cs_<prefix> (see keys list)")
    rotate.add_argument(
        "--overlap",
        type=float,
        default=DEFAULT_OVERLAP_HOURS,
        metavar="HOURS",
        help=(
            "hours the old key keeps working, for the clients to switch "
            f"(default {DEFAULT_OVERLAP_HOURS:g}; 0: it stops at once)"
        ),
    )
    _expiry_arguments(rotate, "the new key")
    _data_dir_argument(rotate)
    rotate.set_defaults(run=run_rotate)


def _expiry_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--expires-in",
        type=float,
        default=None,
        metavar="DAYS",
        help=f"{what} expires this many days from now (default: never)",
    )
    group.add_argument(
        "--expires-at",
        default=None,
        metavar="DATE",
        help=(
            f"{what} expires at this ISO 8601 date or time (a date: its midnight UTC; a "
            "time without an offset: UTC)"
        ),
    )


def _data_dir_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="the service's data directory (default: CABLESPAN_DATA_DIR or the settings')",
    )


def expiry(
    expires_in_days: float | None, expires_at: str | None, at: datetime | None = None
) -> str | None:
    """The stored expiry of ``--expires-in DAYS`` or ``--expires-at DATE`` (None:
    never), as `cablespan.service.store.now` writes times; an expiry that is not in the
    future, or not a finite number of days up to `MAX_DAYS`, is an `InputError`."""
    from cablespan.geometry.errors import InputError

    at = at or datetime.now(timezone.utc)
    if expires_in_days is not None:
        if not math.isfinite(expires_in_days) or not 0 < expires_in_days <= MAX_DAYS:
            raise InputError(
                "--expires-in",
                f"= {expires_in_days:g} days; expected a number of days above 0, up to {MAX_DAYS}",
            )
        when = at + timedelta(days=expires_in_days)
    elif expires_at is not None:
        try:
            when = datetime.fromisoformat(expires_at.strip())
        except ValueError:
            raise InputError(
                "--expires-at",
                f"= {expires_at!r}; expected an ISO 8601 date or time, e.g. 2027-01-31 "
                "or 2027-01-31T12:00:00+01:00",
            ) from None
        if when.tzinfo is None:
            when = when.replace(tzinfo=timezone.utc)
        when = when.astimezone(timezone.utc)
        if when <= at:
            raise InputError(
                "--expires-at", f"= {expires_at!r} is not in the future (now {_text(at)})"
            )
        if when > at + timedelta(days=MAX_DAYS):
            raise InputError("--expires-at", f"= {expires_at!r} is more than {MAX_DAYS} days away")
    else:
        return None
    return _text(when)


def _text(when: datetime) -> str:
    return when.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _open_store(args: argparse.Namespace) -> Any:
    from cablespan.service.settings import get_settings
    from cablespan.service.store import Store

    settings = get_settings()
    data_dir = args.data_dir if args.data_dir is not None else settings.data_dir
    return Store(
        data_dir,
        busy_timeout_ms=int(settings.db_busy_timeout_s * 1000),
        database_url=settings.database_url,
    )


def _key_id(value: str) -> str:
    """The bare prefix of an ``ID`` argument (``cs_<prefix>`` or ``<prefix>``)."""
    from cablespan.geometry.errors import InputError
    from cablespan.service.store import bare_prefix, key_prefix

    value = value.strip()
    prefix = key_prefix(value) if value.count("_") >= 2 else bare_prefix(value)
    if not prefix or not prefix.isalnum():
        raise InputError("ID", f"= {value!r}; expected a key id cs_<prefix> (see keys list)")
    return prefix


def _describe(key: Any) -> str:
    expires = f"expires {key.expires_at}" if key.expires_at else "never expires"
    return f"scopes {' '.join(key.scopes)}; {expires}"


def run_create(args: argparse.Namespace) -> int:
    from cablespan.geometry.errors import InputError
    from cablespan.service import scopes

    name = args.tenant.strip()
    if not name:
        raise InputError("--tenant", "expected a non-empty tenant name")
    key_scopes = scopes.parse(args.scope)
    expires_at = expiry(args.expires_in, args.expires_at)
    store = _open_store(args)
    try:
        tenant_id, key = store.create_api_key(name, key_scopes, expires_at)
        record = store.check_api_key(key).key
    finally:
        store.close()
    print(f"tenant {name} ({tenant_id}); database {store.backend.describe()}")
    print(f"key cs_{record.prefix}: {_describe(record)}")
    print("API key (shown once; send it as 'Authorization: Bearer <key>'):")
    print(key)
    return 0


def run_list(args: argparse.Namespace) -> int:
    from cablespan.service.cli.console import print_table, table

    store = _open_store(args)
    try:
        keys = store.list_api_keys(args.tenant)
    finally:
        store.close()
    rows = [key.public() for key in keys]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    tab = table(["id", "tenant", "scopes", "created", "expires", "last used", "state"])
    for row in rows:
        state = row["state"]
        if row["revoked_at"]:
            state += f" {_short(row['revoked_at'])}"
        if row["replaced_by"]:
            state += f" (rotated to {row['replaced_by']})"
        tab.add_row(
            row["id"],
            row["tenant"],
            ",".join(row["scopes"]),
            _short(row["created_at"]),
            _short(row["expires_at"]) or "never",
            _short(row["last_used_at"]) or "never",
            state,
        )
    print_table(tab)
    if not rows:
        print("no API keys" + (f" for the tenant {args.tenant}" if args.tenant else ""))
    return 0


def _short(when: str | None) -> str:
    """An ISO time to the second: 2026-12-24T04:20:00Z."""
    return "" if when is None else when[:19] + "Z"


def run_revoke(args: argparse.Namespace) -> int:
    from cablespan.geometry.errors import InputError

    prefix = _key_id(args.id)
    store = _open_store(args)
    try:
        record = store.revoke_api_key(prefix)
    finally:
        store.close()
    if record is None:
        raise InputError("ID", f"= {args.id!r}: no API key has this id (see keys list)")
    print(f"key cs_{record.prefix} of tenant {record.tenant} revoked at {record.revoked_at}")
    return 0


def run_rotate(args: argparse.Namespace) -> int:
    from cablespan.geometry.errors import InputError

    prefix = _key_id(args.id)
    overlap = args.overlap
    if not math.isfinite(overlap) or not 0 <= overlap <= MAX_OVERLAP_HOURS:
        raise InputError(
            "--overlap", f"= {overlap:g} hours; expected 0 to {MAX_OVERLAP_HOURS} hours"
        )
    expires_at = expiry(args.expires_in, args.expires_at)
    store = _open_store(args)
    try:
        old, new, key = store.rotate_api_key(prefix, overlap * 3600.0, expires_at)
    except KeyError:
        raise InputError("ID", f"= {args.id!r}: no API key has this id (see keys list)") from None
    except ValueError as exc:
        raise InputError("ID", str(exc)) from None
    finally:
        store.close()
    print(f"tenant {new.tenant} ({new.tenant_id}); database {store.backend.describe()}")
    print(f"old key cs_{old.prefix} works until {old.expires_at}")
    print(f"new key cs_{new.prefix}: {_describe(new)}")
    print("API key (shown once; send it as 'Authorization: Bearer <key>'):")
    print(key)
    return 0
