"""Who may do what: the bearer token, loopback binding, and the Host header.

* **Writes** (add, remove) need ``Authorization: Bearer TOKEN``; the token comes from
  ``--token-file`` or ``$BIPED_TOKEN`` and is compared with :func:`hmac.compare_digest`, in
  constant time. A server started without a token takes no writes at all (403).
* **Reads** are open while the server listens on loopback only; ``--read-token`` asks the
  token for reads too, and a server on any other address always asks it (and refuses to start
  without a token): nobody on the network reads or writes the library anonymously.
* **Host header**: a loopback server answers only requests addressed to a loopback name
  (``127.0.0.1``, ``localhost``, ``[::1]``) or the address it was bound to, so a web page on
  another site whose name an attacker points at 127.0.0.1 (DNS rebinding) cannot read it.
* **No CORS**: no ``Access-Control-*`` header is ever sent, so a page of another origin can
  neither read answers nor send the ``Authorization`` header.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from engine.errors import ConfigError

TOKEN_ENV = "BIPED_TOKEN"
#: Shortest token accepted: 16 characters of a random token (``openssl rand -hex 16`` gives 32)
#: are 64 bits or more, beyond guessing over a network.
MIN_TOKEN_CHARS = 16
#: Largest token file read: a token is one line; anything bigger is not a token file.
MAX_TOKEN_FILE_BYTES = 4096
LOOPBACK_NAMES = ("localhost",)


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) only reaches this machine."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def load_token(token_file: str | None, environ: dict | None = None) -> str | None:
    """The write token: the first line of ``token_file`` when given, else ``$BIPED_TOKEN``,
    else None. A token shorter than :data:`MIN_TOKEN_CHARS` or an unreadable file is a
    :class:`~engine.errors.ConfigError`."""
    environ = os.environ if environ is None else environ
    if token_file is not None:
        path = Path(token_file)
        try:
            if path.stat().st_size > MAX_TOKEN_FILE_BYTES:
                raise ConfigError(f"--token-file {token_file}: larger than {MAX_TOKEN_FILE_BYTES} bytes; a token"
                                  " file holds one line")
            text = path.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"--token-file {token_file}: cannot read it ({getattr(exc, 'strerror', None) or exc})") \
                from None
        where = f"--token-file {token_file}"
    elif environ.get(TOKEN_ENV) is not None:
        text, where = environ[TOKEN_ENV].strip(), f"${TOKEN_ENV}"
    else:
        return None
    if "\n" in text or len(text) < MIN_TOKEN_CHARS:
        raise ConfigError(f"{where}: the token must be one line of at least {MIN_TOKEN_CHARS} characters"
                          f" (e.g. openssl rand -hex 16), got {len(text.splitlines()[0]) if text else 0}")
    return text


@dataclass(frozen=True)
class Access:
    """The server's access rules: its token (None: no writes), whether reads need it, and
    the names a request may address it by (empty: any)."""

    token: str | None
    read_token: bool
    hosts: frozenset[str] = frozenset()

    @classmethod
    def for_bind(cls, host: str, port: int, token: str | None, read_token: bool) -> Access:
        """The rules of a server bound to ``host:port``; ConfigError for a non-loopback host
        without a token."""
        if not is_loopback(host):
            if token is None:
                raise ConfigError(f"--host {host} is not a loopback address: give a token (--token-file FILE or"
                                  f" ${TOKEN_ENV}) so nobody on the network reads or writes without it")
            return cls(token, True)
        names = {"127.0.0.1", "localhost", "[::1]", host.lower() if ":" not in host else f"[{host.strip('[]')}]"}
        return cls(token, read_token, frozenset(f"{name}:{port}" for name in names) | frozenset(names))

    def host_allowed(self, host_header: str | None) -> bool:
        return not self.hosts or (host_header or "").lower() in self.hosts

    def check(self, authorization: str | None, *, write: bool) -> tuple[int, str] | None:
        """None when the request may go on, else (HTTP status, message): 401 without a
        bearer token where one is needed, 403 for a wrong one or a server without one."""
        if not write and not self.read_token:
            return None
        if self.token is None:
            return 403, "this server takes no writes: start it with --token-file FILE or $BIPED_TOKEN"
        scheme, _, given = (authorization or "").partition(" ")
        if scheme.lower() != "bearer" or not given.strip():
            return 401, f"{'writes' if write else 'reads'} need the header 'Authorization: Bearer TOKEN'"
        if not hmac.compare_digest(given.strip().encode("utf-8"), self.token.encode("utf-8")):
            return 403, "the bearer token is not this server's"
        return None
