"""keys init (files, modes, names) and zenoh access control by certificate role."""

from __future__ import annotations

import ipaddress
import os
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID

from teleop.credentials import certificate_common_name, parse_hosts
from teleop.protocol.credentials import ROLES, KeysDir
from teleop.core.errors import UserError
from teleop.link import MasterLink, SlaveLink, free_tcp_endpoint
from teleop.protocol.messages import Feedback, SafetyState
from teleop.transport_options import TransportOptions
from tests.security import attacker as atk
from tests.security.conftest import until

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def test_keys_init_writes_a_ca_role_certificates_and_the_rig_key(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "teleop", "keys", "init", str(tmp_path / "k"), "--hosts",
                          "slave-pc,10.0.0.2"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    keys = KeysDir(tmp_path / "k")
    ca = x509.load_pem_x509_certificate(keys.ca_cert.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for role in ROLES:
        cert = x509.load_pem_x509_certificate(keys.cert(role).read_bytes())
        assert certificate_common_name(keys.cert(role)) == role
        assert cert.issuer == ca.subject
        cert.verify_directly_issued_by(ca)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "slave-pc"}
        assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address("127.0.0.1"),
                                                                ipaddress.ip_address("10.0.0.2")}
        assert stat.S_IMODE(keys.key(role).stat().st_mode) == 0o600
    assert stat.S_IMODE(keys.ca_key.stat().st_mode) == 0o600
    assert stat.S_IMODE(keys.rig_key.stat().st_mode) == 0o600 and len(keys.rig_key.read_bytes()) == 32
    before = {p: p.read_bytes() for p in keys.all_files()}
    again = subprocess.run([sys.executable, "-m", "teleop", "keys", "init", str(tmp_path / "k")],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1
    assert "not overwriting" in again.stderr
    assert {p: p.read_bytes() for p in keys.all_files()} == before  # nothing touched


def test_hosts_are_checked_and_a_node_needs_its_own_files(tmp_path: Path, rig_keys: KeysDir) -> None:
    assert parse_hosts(" a.example , 10.1.2.3,a.example") == ("a.example", "10.1.2.3")
    with pytest.raises(UserError, match="not a host name"):
        parse_hosts("bad host")
    with pytest.raises(UserError, match="no such directory"):
        KeysDir(tmp_path / "nope").require("slave")
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "ca.pem").write_bytes(rig_keys.ca_cert.read_bytes())
    with pytest.raises(UserError, match="slave.pem missing"):
        KeysDir(partial).require("slave")
    (partial / "slave.pem").write_bytes(rig_keys.cert("slave").read_bytes())
    (partial / "slave.key").write_bytes(rig_keys.key("slave").read_bytes())
    os.chmod(partial / "slave.key", 0o644)
    with pytest.raises(UserError, match="chmod 600"):
        KeysDir(partial).require("slave")


def test_access_control_lets_an_observer_subscribe_and_nothing_else(rig_keys: KeysDir) -> None:
    ep, rig = free_tcp_endpoint(protocol="tls"), f"acl{os.getpid()}"
    kd = rig_keys.root
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,), keys_dir=kd), "s1")
    master = MasterLink(TransportOptions(rig_id=rig, connect=(ep,), keys_dir=kd), "m1")
    observer = atk.raw_session(ep, ca=rig_keys.ca_cert, cert=rig_keys.cert("observer"), key=rig_keys.key("observer"))
    # a "slave" certificate may publish feedback, but not commands
    fake_slave = atk.raw_session(ep, ca=rig_keys.ca_cert, cert=rig_keys.cert("slave"), key=rig_keys.key("slave"))
    spy = atk.Eavesdropper(observer, rig).start()
    try:
        assert master.wait_for_slave(5.0)
        master.claim()
        master.send_heartbeat()
        first = master.send_command(1.0, deadman=True)
        assert until(lambda: slave.inputs().command is not None)
        for _ in range(20):
            slave.publish(Feedback(0.0, 0, 1.0, 0.0, 0.0, 0.0, SafetyState.FOLLOWING))
            time.sleep(0.002)
        assert until(lambda: len(spy.on("feedback")) >= 20)  # it sees the session
        assert any("/alive/slave/" in k for k in spy.alive)
        version = atk.version_of(spy.on("feedback")[0].payload)
        for who in (observer, fake_slave):
            for i in range(10):
                who.put(f"fracture/{rig}/command", atk.forge_command(version, 10**6 + i, 20.0, master.token))
                who.put(f"fracture/{rig}/heartbeat/master", atk.forge_heartbeat(version, 10**6 + i, "m1"))
            tok = who.liveliness().declare_token(f"fracture/{rig}/alive/master/intruder")  # noqa: F841
            assert atk.ask(who, f"fracture/{rig}/claim", atk.forge_claim(version, "m1", True), None, 0.5) == []
        observer.put(f"fracture/{rig}/feedback", spy.on("feedback")[0].payload)  # not even slave traffic
        time.sleep(0.5)
        # refused by zenoh at the slave's ingress: the slave never saw one of them
        st = slave.stats()
        assert st["command"].received == 1 and st["command"].rejected == 0 and st["command"].decode_errors == 0
        assert st["heartbeat_master"].rejected == 0
        assert slave.inputs().command == first and slave.inputs().master_id == "m1"
        assert "intruder" not in slave._alive_masters
        assert master.stats()["feedback"].received == 20
    finally:
        observer.close()
        fake_slave.close()
        master.close()
        slave.close()
