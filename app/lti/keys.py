"""The tool's RSA key pair: it signs deep-linking responses and the client assertions of the token requests;
``GET /lti/jwks`` publishes its public half (and, for a while after a rotation, the previous one).

The pair is generated on first use and kept in ``<data dir>/lti_tool_keys.json`` (mode 0600): the current
private key (PEM, PKCS #8) and the public JWKs of earlier keys with the time each was retired. Every process
of a server reads the same file and notices a rotation by the file's modification time. Key generation,
PEM and JWK conversion are the ``cryptography`` package's and PyJWT's.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
import threading
import time
from pathlib import Path
from typing import Any, Callable, Optional

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import rsa
from jwt.algorithms import RSAAlgorithm

__all__ = ["ToolKeys", "KEY_FILE", "ALGORITHM"]

log = logging.getLogger("app.lti")

#: The file in the data folder.
KEY_FILE = "lti_tool_keys.json"
#: The only signing algorithm LTI 1.3 requires of tools and platforms.
ALGORITHM = "RS256"


def _kid(public_key: rsa.RSAPublicKey) -> str:
    """A stable key id: the first 16 hex digits of the SHA-256 of the public key's DER encoding."""
    der = public_key.public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return hashlib.sha256(der).hexdigest()[:16]


def _public_jwk(public_key: rsa.RSAPublicKey, kid: str) -> dict[str, Any]:
    jwk = RSAAlgorithm.to_jwk(public_key, as_dict=True)
    jwk.pop("key_ops", None)  # RFC 7517 4.3: not together with "use", which is what LTI platforms read
    return {**jwk, "kid": kid, "alg": ALGORITHM, "use": "sig"}


def _new_key(now: float) -> dict[str, Any]:
    key = rsa.generate_private_key(public_exponent=65537, key_size=2048)
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption()).decode()
    return {"kid": _kid(key.public_key()), "created_at": now, "private_key_pem": pem}


class ToolKeys:
    """The tool's signing key and its JSON Web Key Set.

    Parameters
    ----------
    data_dir
        The server's data folder (``Settings.resolved_data_dir()``); the key file is made there on first use.
    keep_previous_s
        How long a retired key stays in the JWKS after :meth:`rotate` [s] (platforms cache the JWKS, and
        assertions signed just before the rotation are still in flight). Default one week.
    clock
        POSIX time source.
    """

    def __init__(self, data_dir: Path, keep_previous_s: float = 7 * 86_400.0,
                 clock: Callable[[], float] = time.time):
        self.path = Path(data_dir) / KEY_FILE
        self.keep_previous_s = keep_previous_s
        self.clock = clock
        self._lock = threading.Lock()
        self._doc: Optional[dict[str, Any]] = None
        self._mtime: Optional[int] = None
        self._private: Any = None

    # -- the file ---------------------------------------------------------------------------------
    def _write(self, doc: dict[str, Any], replace: bool) -> bool:
        """Write ``doc`` (mode 0600); ``replace`` False: only if there is no file yet (False if one appeared)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f, indent=1)
                f.flush()
                os.fsync(f.fileno())
            if replace:
                os.replace(tmp, self.path)
                return True
            try:
                os.link(tmp, self.path)  # fails if another process made the file first: theirs wins
                return True
            except FileExistsError:
                return False
        finally:
            if tmp.exists():
                tmp.unlink()

    def _load(self) -> dict[str, Any]:
        """The key document, read again when the file changed; made on first use."""
        with self._lock:
            try:
                st = self.path.stat()
            except FileNotFoundError:
                if self._write({"version": 1, "current": _new_key(self.clock()), "previous": []}, replace=False):
                    log.info("lti: generated the tool's key pair in %s", self.path)
                st = self.path.stat()
            if self._doc is None or st.st_mtime_ns != self._mtime:
                if st.st_mode & 0o077:
                    os.chmod(self.path, 0o600)  # a private key readable by others: narrow it
                    log.warning("lti: %s was readable by other users; its mode is now 0600", self.path)
                doc = json.loads(self.path.read_text())
                self._private = serialization.load_pem_private_key(doc["current"]["private_key_pem"].encode(),
                                                                   password=None)
                self._doc, self._mtime = doc, st.st_mtime_ns
            return self._doc

    # -- what the tool uses --------------------------------------------------------------------------
    def signing_key(self) -> tuple[str, Any]:
        """``(kid, private key)`` of the current key, for :func:`jwt.encode` with ``headers={"kid": kid}``."""
        doc = self._load()
        return doc["current"]["kid"], self._private

    def jwks(self) -> dict[str, Any]:
        """The public keys: the current one first, then the retired ones of the last ``keep_previous_s``."""
        doc = self._load()
        kid, private = doc["current"]["kid"], self._private
        now = self.clock()
        keys = [_public_jwk(private.public_key(), kid)]
        keys += [p["jwk"] for p in doc.get("previous", []) if now - p["retired_at"] < self.keep_previous_s]
        return {"keys": keys}

    def rotate(self) -> dict[str, Any]:
        """Make a new current key; the old public key stays in the JWKS for ``keep_previous_s``.

        Returns
        -------
        dict
            ``{"kid": new key id, "previous": [kids still published]}``.
        """
        doc = self._load()
        now = self.clock()
        old = doc["current"]
        previous = [{"kid": old["kid"], "retired_at": now, "jwk": _public_jwk(self._private.public_key(), old["kid"])}]
        previous += [p for p in doc.get("previous", []) if now - p["retired_at"] < self.keep_previous_s]
        new = _new_key(now)
        with self._lock:
            self._write({"version": 1, "current": new, "previous": previous}, replace=True)
            self._doc = None
        log.info("lti: rotated the tool's key: %s -> %s", old["kid"], new["kid"])
        return {"kid": new["kid"], "previous": [p["kid"] for p in previous]}
