"""What an API key may do: its scopes.

Four scopes, three of them nested::

    read    GET every /v1 resource of the key's tenant
    verify  read, and every /v1 operation that computes, creates or cancels
    admin   verify, and the operator's routes (/metrics)
    metrics GET /metrics only (a Prometheus scraper's key; admin has it too)

A key stores the scopes it was given (``"verify"``); what it may do is their closure
(`granted`: ``verify`` grants ``read`` too), so that a key that can start a job can
also poll it. A key created without ``--scope`` gets `DEFAULT_SCOPES`, which is what
every key could do before scopes existed: read and verify, within its tenant. The store's
migration 5 gives the same to every key created before it (`cablespan.service.store`).

Framework-free: the HTTP dependencies that require a scope are in
`cablespan.service.http.auth`; a missing scope is `MissingScope`, answered 403.
"""

from __future__ import annotations

from collections.abc import Iterable

from cablespan.geometry.errors import CablespanError, InputError

READ = "read"
VERIFY = "verify"
ADMIN = "admin"
METRICS = "metrics"
# Each scope and the scopes it grants besides itself.
IMPLIES: dict[str, tuple[str, ...]] = {
    READ: (),
    VERIFY: (READ,),
    ADMIN: (VERIFY, READ, METRICS),
    METRICS: (),
}
SCOPES: tuple[str, ...] = tuple(IMPLIES)
DEFAULT_SCOPES: tuple[str, ...] = (VERIFY,)


class MissingScope(CablespanError):
    """The key is valid but lacks the scope the operation needs (403).

    scope : the scope the operation needs
    held : the scopes the key was given
    """

    def __init__(self, scope: str, held: Iterable[str]) -> None:
        self.scope = scope
        self.held = tuple(held)
        super().__init__(
            f"this operation needs the scope {scope!r}; the key has "
            f"{', '.join(repr(s) for s in self.held) or 'none'}"
        )


def granted(scopes: Iterable[str]) -> frozenset[str]:
    """Every scope that ``scopes`` grant (each one and what it implies)."""
    out: set[str] = set()
    for scope in scopes:
        out.add(scope)
        out.update(IMPLIES.get(scope, ()))
    return frozenset(out)


def require(scope: str, held: Iterable[str]) -> None:
    """Raise `MissingScope` unless the scopes ``held`` grant ``scope``."""
    held = tuple(held)
    if scope not in granted(held):
        raise MissingScope(scope, held)


def parse(values: Iterable[str], field: str = "--scope") -> tuple[str, ...]:
    """The scopes named by ``values`` (each may be a comma-separated list), in the
    order of `SCOPES`, without repeats; an unknown name is an `InputError` on
    ``field``. No value at all gives `DEFAULT_SCOPES`."""
    names = [name.strip() for value in values for name in value.split(",") if name.strip()]
    for name in names:
        if name not in IMPLIES:
            raise InputError(field, f"unknown scope {name!r}; expected one of {', '.join(SCOPES)}")
    if not names:
        return DEFAULT_SCOPES
    return tuple(scope for scope in SCOPES if scope in names)


def dumps(scopes: Iterable[str]) -> str:
    """The stored form: scope names separated by spaces (as OAuth's ``scope``)."""
    return " ".join(scopes)


def loads(text: str) -> tuple[str, ...]:
    return tuple(text.split())
