"""A throw-away PKI for TLS tests: a CA and a server certificate for 127.0.0.1, by openssl.

Zenoh's TLS (rustls) refuses a self-signed CA certificate as the server's own, so the
server certificate is a separate leaf (``CA:FALSE``) signed by the CA, valid for
``IP:127.0.0.1`` and ``DNS:localhost``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import json5

OPENSSL_TIMEOUT_S = 30.0
EXAMPLES = Path(__file__).resolve().parent.parent / "docs" / "zenoh"
"""The shipped Zenoh configuration examples (router-tls.json5, client-tls.json5, ...)."""


@dataclass(frozen=True)
class Pki:
    ca: Path     # the CA certificate (PEM): clients' root_ca_certificate
    cert: Path   # the server certificate (PEM): the router's listen_certificate
    key: Path    # its private key (PEM): the router's listen_private_key


def unavailable() -> str | None:
    """Why certificates cannot be made here (None when they can)."""
    return None if shutil.which("openssl") else "the openssl command-line tool is not installed"


def make_pki(d: Path) -> Pki:
    """Write a CA and a 127.0.0.1 server certificate (EC P-256, 2 days) into ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=OPENSSL_TIMEOUT_S)

    openssl("req", "-x509", *ec, "-keyout", str(d / "ca.key"), "-out", str(d / "ca.pem"), "-days", "2",
            "-subj", "/CN=diffmas test CA")
    openssl("req", *ec, "-keyout", str(d / "server.key"), "-out", str(d / "server.csr"), "-subj", "/CN=localhost")
    (d / "server.ext").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n")
    openssl("x509", "-req", "-in", str(d / "server.csr"), "-CA", str(d / "ca.pem"), "-CAkey", str(d / "ca.key"),
            "-CAcreateserial", "-out", str(d / "server.pem"), "-days", "2", "-extfile", str(d / "server.ext"))
    return Pki(ca=d / "ca.pem", cert=d / "server.pem", key=d / "server.key")


def _example_with(d: Path, name: str, tls: dict[str, str]) -> Path:
    """The shipped example ``docs/zenoh/NAME`` written into ``d`` with its TLS paths set to ``tls``."""
    cfg = json5.loads((EXAMPLES / name).read_text())
    if set(tls) != set(cfg["transport"]["link"]["tls"]):  # the example must name exactly these
        raise ValueError(f"{EXAMPLES / name}: expected TLS keys {sorted(tls)}")
    cfg["transport"]["link"]["tls"] = tls
    out = d / name
    out.write_text(json.dumps(cfg))
    return out


def zenoh_tls_configs(pki: Pki, d: Path) -> tuple[Path, Path]:
    """``--zenoh-config`` files for the router and for the other nodes, from the shipped
    TLS examples with ``pki``'s files: (router-tls.json5, client-tls.json5) in ``d``."""
    router = _example_with(d, "router-tls.json5", {"listen_certificate": str(pki.cert),
                                                   "listen_private_key": str(pki.key)})
    return router, _example_with(d, "client-tls.json5", {"root_ca_certificate": str(pki.ca)})
