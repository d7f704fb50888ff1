"""Binding a claim to the session that made it: a per-claim key and message tags.

zenoh does not tell a subscriber or a queryable which session sent a sample
or a query (``source_info`` is filled in by the sender, if at all, so it
proves nothing). The claim is therefore bound to a secret only the claiming
session knows:

- the master draws a fresh 32-byte **claim key** for every claim and sends
  it as the *attachment* of its claim query. A query travels only to the
  queryables on the claim key (with ``--keys``: only a ``slave`` certificate
  may declare one, over TLS), never to subscribers, so an observer of the rig
  never sees it;
- every command, heartbeat and release of that claim carries as its
  attachment the **tag** ``HMAC-SHA256(claim key, payload)[:16]``;
- the slave accepts a command or heartbeat only with a valid tag of the
  current claim, and a claim request naming the holder only with the
  holder's key (an idempotent retry), so neither a master id read from a
  heartbeat nor a token read from a command gives anything, and a replayed
  message is refused by its sequence number (new claim, new key, new sequence).

Pure functions; the wire format of the messages themselves is unchanged.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

CLAIM_KEY_BYTES = 32
TAG_BYTES = 16


def new_claim_key() -> bytes:
    """A fresh random claim key."""
    return secrets.token_bytes(CLAIM_KEY_BYTES)


def tag(key: bytes, payload: bytes) -> bytes:
    """The attachment that authenticates ``payload`` under ``key``."""
    return hmac.new(key, payload, hashlib.sha256).digest()[:TAG_BYTES]


def verify(key: bytes, payload: bytes, attachment: bytes | None) -> bool:
    """True if ``attachment`` is ``payload``'s tag under ``key`` (constant time)."""
    if not key or attachment is None or len(attachment) != TAG_BYTES:
        return False
    return hmac.compare_digest(tag(key, payload), attachment)


def same_key(a: bytes, b: bytes) -> bool:
    """Constant-time key comparison (a claim retry must present the holder's key)."""
    return len(a) == len(b) and hmac.compare_digest(a, b)
