"""Configuration hashes: a cache records the settings that made it."""

from __future__ import annotations

import hashlib
import json


def canonical_json(config: dict) -> str:
    """Sorted-key compact JSON: the same settings always give the same text."""
    return json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(config: dict) -> str:
    """16 hex digits of the SHA-256 of :func:`canonical_json`."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:16]


def describe_difference(stored: dict, wanted: dict, prefix: str = "") -> str:
    """The first setting that differs between two configurations, in words."""
    for key in sorted(set(stored) | set(wanted)):
        a, b = stored.get(key, "<unset>"), wanted.get(key, "<unset>")
        if isinstance(a, dict) and isinstance(b, dict):
            inner = describe_difference(a, b, f"{prefix}{key}.")
            if inner:
                return inner
        elif a != b:
            return f"{prefix}{key} was {a!r}, now {b!r}"
    return ""
