"""Zenoh's security settings: loopback and no scouting by default; the documented TLS +
user/password configuration admits the right peer and not a wrong password."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from remote_helpers import REPO, free_port

from sadiff_core.remote.zenoh_config import ZenohConfig


def test_default_sessions_are_loopback_without_scouting():
    c = ZenohConfig.loopback(7447, listen=True).to_zenoh()
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(c.get_json("mode")) == "router"
    assert json.loads(ZenohConfig.loopback(7447).to_zenoh().get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_a_missing_or_broken_config_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        ZenohConfig(file=tmp_path / "nope.json5").to_zenoh()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ValueError, match="is not valid"):
        ZenohConfig(file=bad).to_zenoh()


def _certs(d: Path) -> None:
    run = lambda *a: subprocess.run(a, cwd=d, check=True, capture_output=True)  # noqa: E731
    run(
        "openssl",
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=sadiff-test-ca",
    )
    run(
        "openssl",
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "studio-key.pem",
        "-out",
        "studio.csr",
        "-subj",
        "/CN=localhost",
    )
    (d / "san.cnf").write_text("subjectAltName=DNS:localhost\n")
    run(
        "openssl",
        "x509",
        "-req",
        "-in",
        "studio.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca-key.pem",
        "-CAcreateserial",
        "-out",
        "studio-cert.pem",
        "-days",
        "2",
        "-extfile",
        "san.cnf",
    )
    (d / "zenoh-users.txt").write_text("studio:change-me\nexecutor:another-secret\n")


def _config(template: str, d: Path, port: int, listener: bool, user: str, password: str) -> Path:
    ep = f'"tls/localhost:{port}"'
    text = template.replace('"tls/studio.example.lan:7447"', ep)
    if not listener:
        text = text.replace('mode: "router"', 'mode: "client"')
        text = re.sub(r"listen: \{ endpoints: \[[^\]]*\] \}", "listen: { endpoints: [] }", text)
        text = re.sub(r"connect: \{ endpoints: \[\] \}", f"connect: {{ endpoints: [{ep}] }}", text)
    text = text.replace("/etc/sadiff/", f"{d}/").replace('user: "studio"', f'user: "{user}"')
    text = text.replace('password: "change-me"', f'password: "{password}"')
    path = d / f"{user}-{password}.json5"
    path.write_text(text)
    return path


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make test certificates")
def test_the_documented_tls_config_admits_the_right_peer_only(tmp_path):
    _certs(tmp_path)
    template = (REPO / "docs" / "zenoh-tls.json5").read_text()
    port = free_port()
    listener = ZenohConfig(file=_config(template, tmp_path, port, True, "studio", "change-me")).open()
    sub = listener.declare_subscriber("sadiff/test")
    try:
        heard = {}
        for user, password in (("executor", "another-secret"), ("executor", "wrong")):
            try:
                peer = ZenohConfig(file=_config(template, tmp_path, port, False, user, password)).open()
            except zenoh.ZError as e:  # a client the router refuses cannot open at all
                heard[password] = f"refused: {e}"
                continue
            try:
                for _ in range(25):
                    peer.put("sadiff/test", password)
                    time.sleep(0.2)
                    s = sub.try_recv()
                    if s is not None:
                        heard[password] = s.payload.to_bytes().decode()
                        break
            finally:
                peer.close()
        assert heard["another-secret"] == "another-secret"
        assert heard.get("wrong", "refused").startswith("refused")
    finally:
        listener.close()
