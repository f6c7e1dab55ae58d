"""Zenoh sessions from one typed config (peer, client or router), safe by default:
multicast scouting off, and nothing listened on or connected to unless configured.

A Python session opened in ``router`` mode is a working router, so a ground station can be
the fleet's router without a ``zenohd`` binary; a standalone ``zenohd`` works the same way.
"""

from __future__ import annotations

import json
from typing import Literal

import zenoh
from pydantic import BaseModel, ConfigDict, Field


class TLSConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")
    root_ca_certificate: str = Field(description="path to the CA certificate (PEM)")
    listen_certificate: str | None = None
    listen_private_key: str | None = None
    connect_certificate: str | None = None
    connect_private_key: str | None = None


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
