"""Idempotency keys in the database: the first answer of a POST, per tenant and key.

`IdempotencyKeys.begin` reserves a key for a request (one INSERT … ON CONFLICT DO
NOTHING: of two replicas receiving the same key at once, one runs the request and
the other sees the reservation), `IdempotencyKeys.end` stores the answer or frees
the key. The HTTP side (which requests, which answers are kept, the 422 and 409) is
`cablespan.service.http.idempotency`; the table is ``idempotency_keys``
(`cablespan.service.store.MIGRATIONS` step 3).
"""

from __future__ import annotations

import json
from typing import Any

from cablespan.service.store import Store, dumps, now


class IdempotencyKeys:
    """The ``idempotency_keys`` rows of one store."""

    def __init__(self, store: Store) -> None:
        self.store = store

    def begin(
        self, tenant: str, key: str, request_sha256: str, stale_before: str
    ) -> dict[str, Any] | None:
        """Reserve ``key`` for a request of ``tenant`` whose body hashes to
        ``request_sha256``. None: reserved, run the request (then `end`).
        Otherwise the stored row: ``{"request_sha256", "status", "headers", "body"}``,
        ``status`` None while the first request still runs. A reservation older than
        ``stale_before`` (its replica died) is taken over."""
        with self.store.write() as conn:
            inserted = conn.execute(
                "INSERT INTO idempotency_keys (tenant_id, key, request_sha256, status,"
                " headers, body, created_at) VALUES (?, ?, ?, NULL, NULL, NULL, ?)"
                " ON CONFLICT DO NOTHING RETURNING key",
                (tenant, key, request_sha256, now()),
            ).fetchone()
            if inserted is not None:
                return None
            taken = conn.execute(
                "UPDATE idempotency_keys SET request_sha256 = ?, created_at = ?"
                " WHERE tenant_id = ? AND key = ? AND status IS NULL AND created_at < ?"
                " RETURNING key",
                (request_sha256, now(), tenant, key, stale_before),
            ).fetchone()
            if taken is not None:
                return None
            row = conn.execute(
                "SELECT request_sha256, status, headers, body FROM idempotency_keys"
                " WHERE tenant_id = ? AND key = ?",
                (tenant, key),
            ).fetchone()
        return {
            "request_sha256": row["request_sha256"],
            "status": row["status"],
            "headers": None if row["headers"] is None else json.loads(row["headers"]),
            "body": None if row["body"] is None else bytes(row["body"]),
        }

    def end(self, tenant: str, key: str, answer: tuple[int, list[list[str]], bytes] | None) -> None:
        """Store the first answer ``(status, headers, body)`` of a reserved key, or
        free the key (``answer`` None: the request may be sent again)."""
        with self.store.write() as conn:
            if answer is None:
                conn.execute(
                    "DELETE FROM idempotency_keys WHERE tenant_id = ? AND key = ?"
                    " AND status IS NULL",
                    (tenant, key),
                )
                return
            status, headers, body = answer
            conn.execute(
                "UPDATE idempotency_keys SET status = ?, headers = ?, body = ?"
                " WHERE tenant_id = ? AND key = ?",
                (int(status), dumps(headers), body, tenant, key),
            )
