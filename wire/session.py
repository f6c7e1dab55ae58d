"""Zenoh sessions from one typed config (peer, client or router), safe by default:
multicast scouting off, and nothing listened on or connected to unless configured.

Transport security (:class:`ZenohSecurity`, a YAML file for ``logicflight groundstation`` and
``monitor --zenoh-security``, the onboard config's ``zenoh_security``): TLS (``tls/host:port``
endpoints) with mutual TLS, user/password login, and on the router the fleet's per-drone
access control (:mod:`wire.acl`).

A Python session opened in ``router`` mode is a working router, so a ground station can be
the fleet's router without a ``zenohd`` binary; a standalone ``zenohd`` works the same way.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


class TLSConfig(BaseModel):
    """Zenoh's ``transport.link.tls`` block (paths to PEM files)."""

    model_config = ConfigDict(extra="forbid")
    root_ca_certificate: str = Field(description="path to the CA certificate (PEM)")
    listen_certificate: str | None = None
    listen_private_key: str | None = None
    connect_certificate: str | None = None
    connect_private_key: str | None = None
    enable_mtls: bool = False  # both sides present certificates signed by the CA


class ZenohSecurity(BaseModel):
    """How one session proves who it is and whom it lets in (every path a PEM or text file).

    * ``tls_root_ca``: the CA that signed the other side's certificate; with it, endpoints are
      ``tls/host:port``. ``tls_certificate`` / ``tls_private_key``: this side's (the router's
      server certificate; a drone's client certificate, whose common name is its id, for
      ``mutual_tls``). ``mutual_tls``: both sides present certificates signed by the CA.
    * ``user`` and ``password_file`` (the password: its first line): this side's login;
      ``credentials_file`` (router): ``user:password`` lines of who may connect.
    * ``acl_drones`` (router): the fleet's drone ids for :func:`wire.acl.fleet_acl` (each
      drone logs in as its id, by username or, with mutual TLS and no credentials, by its
      certificate's common name); ``acl_monitors``: read-only users.
    """

    model_config = ConfigDict(extra="forbid")
    tls_root_ca: Path | None = None
    tls_certificate: Path | None = None
    tls_private_key: Path | None = None
    mutual_tls: bool = False
    user: str | None = None
    password_file: Path | None = None
    credentials_file: Path | None = None
    acl_drones: list[str] = []
    acl_monitors: list[str] = []

    @model_validator(mode="after")
    def _consistent(self) -> "ZenohSecurity":
        if (self.tls_certificate is None) != (self.tls_private_key is None):
            raise ValueError("tls_certificate and tls_private_key go together")
        if (self.tls_certificate is not None or self.mutual_tls) and self.tls_root_ca is None:
            raise ValueError("TLS needs tls_root_ca (the CA that signed the other side's certificate)")
        if self.mutual_tls and self.tls_certificate is None:
            raise ValueError("mutual_tls needs this side's tls_certificate and tls_private_key")
        if (self.user is None) != (self.password_file is None):
            raise ValueError("user and password_file go together")
        if (self.acl_drones or self.acl_monitors) and self.credentials_file is None and not self.mutual_tls:
            raise ValueError("acl_drones needs a way to tell the drones apart: credentials_file (user/password) "
                             "or mutual_tls (certificate common names)")
        return self

    def check_files(self) -> "ZenohSecurity":
        """Raise ValueError naming the first setting whose file does not exist."""
        for name in ("tls_root_ca", "tls_certificate", "tls_private_key", "password_file", "credentials_file"):
            path = getattr(self, name)
            if path is not None and not Path(path).is_file():
                raise ValueError(f"{name}: no such file {path}")
        return self

    def apply(self, config: "SessionConfig", fleet: str = "fleet") -> "SessionConfig":
        """``config`` with this security: TLS on its listen (router, peer) or connect side,
        the login, and on a router the credentials and the fleet's ACL (ValueError naming a
        missing file)."""
        self.check_files()
        update: dict = {}
        if self.tls_root_ca is not None:
            tls = {"root_ca_certificate": str(self.tls_root_ca), "enable_mtls": self.mutual_tls}
            if self.tls_certificate is not None:
                side = "listen" if config.mode == "router" or config.listen else "connect"
                tls[f"{side}_certificate"] = str(self.tls_certificate)
                tls[f"{side}_private_key"] = str(self.tls_private_key)
            update["tls"] = TLSConfig(**tls)
        if self.user is not None:
            update["user"] = self.user
            from wire.signing import read_passphrase

            update["password"] = read_passphrase(self.password_file).decode()
        if config.mode == "router":
            if self.credentials_file is not None:
                update["credentials_file"] = str(self.credentials_file)
            if self.acl_drones or self.acl_monitors:
                from wire.acl import fleet_acl

                identity = "user" if self.credentials_file is not None else "cert"
                update["access_control"] = fleet_acl(fleet, self.acl_drones, identity, self.acl_monitors)
        return config.model_copy(update=update)


def load_zenoh_security(path: str | Path) -> ZenohSecurity:
    """A :class:`ZenohSecurity` YAML file. Raises ValueError naming the file and the field."""
    from pydantic import ValidationError

    from wire.validation import load_yaml_file

    try:
        raw = load_yaml_file(path)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        security = ZenohSecurity.model_validate(raw)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"]) or "(top level)"
        raise ValueError(f"{path}: {where}: {first['msg']}") from None
    try:
        return security.check_files()
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


ENDPOINT = re.compile(r"(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial|vsock)/\S+")  # Zenoh's link protocols


class SessionConfig(BaseModel):
    """Where a session listens and connects. Endpoints as Zenoh writes them: ``tcp/127.0.0.1:7447``."""

    model_config = ConfigDict(extra="forbid")
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=list)
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    tls: TLSConfig | None = None
    user: str | None = None
    password: str | None = None
    credentials_file: str | None = Field(default=None, description="router: 'user:password' lines")
    access_control: dict | None = Field(default=None, description="Zenoh access_control block (wire.acl)")
    lease_ms: int | None = Field(default=None, gt=0,
                                 description="link lease: a silent peer counts as gone after this (Zenoh: 10 s)")

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, endpoints: list[str]) -> list[str]:
        for e in endpoints:
            if not ENDPOINT.match(e):
                hint = f": write it as tcp/{e}" if re.fullmatch(r"[\w.\-\[\]:]+:\d+", e) else ""
                raise ValueError(f"{e!r} is not a Zenoh endpoint (protocol/address, as tcp/127.0.0.1:7447){hint}")
        return endpoints

    def to_json5(self) -> str:
        doc: dict = {
            "mode": self.mode,
            "listen": {"endpoints": self.listen},
            "connect": {"endpoints": self.connect},
            "scouting": {"multicast": {"enabled": self.multicast_scouting},
                         "gossip": {"enabled": self.multicast_scouting}},
        }
        if self.tls is not None:
            doc.setdefault("transport", {})["link"] = {"tls": self.tls.model_dump(exclude_none=True)}
        if self.user is not None or self.credentials_file is not None:
            usrpwd = {"user": self.user, "password": self.password}
            if self.credentials_file is not None:
                usrpwd["dictionary_file"] = self.credentials_file
            doc.setdefault("transport", {})["auth"] = {
                "usrpwd": {k: v for k, v in usrpwd.items() if v is not None}}
        if self.access_control is not None:
            doc["access_control"] = self.access_control
        if self.lease_ms is not None:
            doc.setdefault("transport", {})["link"] = {
                **doc.get("transport", {}).get("link", {}),
                "tx": {"lease": self.lease_ms, "keep_alive": 4}}
        return json.dumps(doc)


def open_session(config: SessionConfig) -> zenoh.Session:
    """Open a Zenoh session; errors name the config problem."""
    try:
        return zenoh.open(zenoh.Config.from_json5(config.to_json5()))
    except Exception as e:  # zenoh raises its own ZError
        raise ValueError(f"cannot open a Zenoh session ({config.mode}, listen {config.listen}, "
                         f"connect {config.connect}): {e}") from None
