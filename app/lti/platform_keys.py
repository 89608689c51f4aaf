"""The platforms' public keys: each platform's JSON Web Key Set, fetched from its registered ``key_set_url``
when a launch needs it (never at start), with a timeout and a size limit, and cached.

A key id the cached set does not have makes one new fetch (a platform that rotated its key), at most once
per ``min_refresh_s`` per URL, so a stream of tokens with made-up key ids cannot make the tool hammer the
platform.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Optional

import httpx
import jwt

__all__ = ["PlatformKeys", "KeySetError"]


class KeySetError(Exception):
    """The platform's key set could not be fetched or read, or has no key for the token; ``str`` says why."""


class PlatformKeys:
    """A cache of the platforms' JWKS.

    Parameters
    ----------
    ttl_s
        How long a fetched set is used before it is fetched again [s].
    min_refresh_s
        Least time between two fetches of one URL for an unknown key id [s].
    timeout_s
        Time limit of one fetch [s].
    max_bytes
        Largest key set accepted.
    clock
        Monotonic time source.
    """

    def __init__(self, ttl_s: float = 600.0, min_refresh_s: float = 10.0, timeout_s: float = 5.0,
                 max_bytes: int = 256_000, clock: Callable[[], float] = time.monotonic):
        self.ttl_s, self.min_refresh_s, self.timeout_s, self.max_bytes = ttl_s, min_refresh_s, timeout_s, max_bytes
        self.clock = clock
        self._lock = threading.Lock()
        self._cache: dict[str, tuple[float, dict[str, Any]]] = {}  # url -> (fetched at, {kid or "": PyJWK})

    def _fetch(self, url: str) -> dict[str, Any]:
        try:
            with httpx.Client(timeout=self.timeout_s, follow_redirects=True) as client:
                with client.stream("GET", url, headers={"Accept": "application/json"}) as resp:
                    if resp.status_code != 200:
                        raise KeySetError(f"the platform's key set {url} answered HTTP {resp.status_code}")
                    body = b""
                    for chunk in resp.iter_bytes():
                        body += chunk
                        if len(body) > self.max_bytes:
                            raise KeySetError(f"the platform's key set {url} is larger than {self.max_bytes} bytes")
        except httpx.HTTPError as exc:
            raise KeySetError(f"could not fetch the platform's key set {url}: {exc}") from None
        try:
            keys = jwt.PyJWKSet.from_json(body.decode()).keys
        except (jwt.PyJWKSetError, jwt.InvalidKeyError, ValueError, UnicodeDecodeError) as exc:
            raise KeySetError(f"the platform's key set {url} is not a usable JWKS: {exc}") from None
        out: dict[str, Any] = {}
        for k in keys:
            if k.public_key_use in (None, "sig"):
                out[k.key_id or ""] = k
        if not out:
            raise KeySetError(f"the platform's key set {url} has no signing key")
        return out

    def key_for(self, url: str, kid: Optional[str]) -> Any:
        """The public key (a :class:`jwt.PyJWK`) with id ``kid`` from the set at ``url``.

        A token without ``kid`` is accepted only when the set has exactly one key.

        Raises
        ------
        KeySetError
            The set cannot be had, or has no such key.
        """
        now = self.clock()
        with self._lock:
            cached = self._cache.get(url)
        fresh = cached is not None and now - cached[0] < self.ttl_s
        if not fresh or (kid or "") not in cached[1] and now - cached[0] >= self.min_refresh_s:
            keys = self._fetch(url)
            with self._lock:
                self._cache[url] = cached = (now, keys)
        keys = cached[1]
        if kid:
            if kid not in keys:
                raise KeySetError(f"the platform's key set has no key {kid!r}")
            return keys[kid]
        if len(keys) != 1:
            raise KeySetError("the token names no key (kid) and the platform's key set has several")
        return next(iter(keys.values()))

    def forget(self, url: str) -> None:
        """Drop the cached set of ``url`` (a platform registration was removed or changed)."""
        with self._lock:
            self._cache.pop(url, None)
