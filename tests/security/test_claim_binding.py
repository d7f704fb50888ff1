"""Claims are bound to the claiming session, not to a self-declared id (issue 12).

The target is the project's SlaveLink with a real MasterLink as the operator;
the attacker is a raw zenoh session building bytes with struct
(tests/security/attacker.py). Without --keys anyone may publish on the rig's
keys, so this is where the binding itself must hold; with --keys the same
attacks come from a second holder of a valid *master* certificate.
"""

from __future__ import annotations

import os
import time

import pytest

from teleop.protocol.credentials import KeysDir
from teleop.link import MasterLink, SlaveLink, free_tcp_endpoint
from teleop.transport_options import TransportOptions
from tests.security import attacker as atk
from tests.security.conftest import until

# on the wall clock in this process (threads, sockets, timeouts): with the process tests, one at a time
# and at normal priority under two xdist workers (tests/conftest.py)
pytestmark = pytest.mark.wallclock


def _rig(tls: KeysDir | None, label: str):  # noqa: ANN202
    proto = "tls" if tls is not None else "tcp"
    ep, rig = free_tcp_endpoint(protocol=proto), f"{label}{os.getpid()}"
    kd = tls.root if tls is not None else None
    slave = SlaveLink(TransportOptions(rig_id=rig, listen=(ep,), keys_dir=kd), "s1")
    # the master listens too, so an attacker can reach it directly (peers do not forward)
    master_ep = free_tcp_endpoint(protocol=proto)
    master = MasterLink(TransportOptions(rig_id=rig, connect=(ep,), listen=(master_ep,), keys_dir=kd), "m1")
    if tls is None:
        rogue = atk.raw_session([ep, master_ep])
    else:  # an insider with a valid master certificate, but not the claiming session
        rogue = atk.raw_session([ep, master_ep], ca=tls.ca_cert, cert=tls.cert("master"), key=tls.key("master"))
    return ep, rig, slave, master, rogue


@pytest.mark.parametrize("secured", [False, True], ids=["plain", "master-cert-insider"])
def test_sniffed_ids_tokens_and_replays_give_nothing(secured: bool, rig_keys: KeysDir) -> None:
    ep, rig, slave, master, rogue = _rig(rig_keys if secured else None, "bind")
    spy = atk.Eavesdropper(rogue, rig).start()
    try:
        assert master.wait_for_slave(5.0)
        master.claim()
        for _ in range(30):
            master.send_heartbeat()
            master.send_command(1.5, deadman=True)
            time.sleep(0.005)
        assert until(lambda: len(spy.on("command")) >= 20, 5.0), "the attacker must see the session"
        cmds, beats = spy.on("command"), spy.on("heartbeat/master")
        holder = atk.heartbeat_node(beats[-1].payload)
        token = atk.command_fields(cmds[-1].payload)[4]
        version = atk.version_of(cmds[-1].payload)
        assert holder == "m1" and token == master.token  # the token is public ...
        before = slave.inputs().command
        assert before is not None

        # ... but it alone moves nothing: sniffed token, forged force, no or a wrong tag
        forged = atk.forge_command(version, 10_000, 20.0, token)
        rogue.put(f"fracture/{rig}/command", forged)
        rogue.put(f"fracture/{rig}/command", forged, attachment=cmds[-1].attachment)
        # the high-sequence lockout of issue 12: a forged command at 2^63 - 10
        rogue.put(f"fracture/{rig}/command", atk.forge_command(version, 2**63 - 10, 20.0, token))
        # heartbeats with the holder's id keep nobody alive
        for i in range(5):
            rogue.put(f"fracture/{rig}/heartbeat/master", atk.forge_heartbeat(version, 10_000 + i, holder))
        assert until(lambda: slave.security_counters()["commands_forged"] == 3, 10.0), slave.security_counters()
        assert until(lambda: slave.security_counters()["heartbeats_forged"] == 5, 10.0), slave.security_counters()
        assert slave.inputs().command == before

        # an exact replay of the genuine, tagged commands: refused by sequence number
        n = atk.replay(rogue, cmds)
        assert until(lambda: slave.stats()["command"].reordered >= n, 10.0), slave.stats()["command"]
        assert slave.inputs().command == before

        # forged claim and release with the holder's id (read from its heartbeat)
        claim_key = f"fracture/{rig}/claim"
        replies = atk.ask(rogue, claim_key, atk.forge_claim(version, holder, release=False), attachment=os.urandom(32),
                          timeout_s=3.0)
        assert replies and atk.claim_reply(replies[0]) == (False, 0, "m1")  # refused, no token handed out
        replies = atk.ask(rogue, claim_key, atk.forge_claim(version, holder, release=True), timeout_s=3.0)
        assert replies and atk.claim_reply(replies[0])[0] is False
        assert slave.holder == "m1" and slave.security_counters()["claims_forged"] == 2

        # the genuine master is not locked out: its next commands still count
        sent = master.send_command(-0.5, deadman=True)
        assert until(lambda: (c := slave.inputs().command) is not None and c.seq == sent.seq, 10.0)
        assert slave.inputs().command.force_cmd_n == -0.5
    finally:
        rogue.close()
        master.close()
        slave.close()


def test_a_new_claim_restarts_the_sequence_and_old_captures_are_worthless() -> None:
    ep, rig, slave, master, rogue = _rig(None, "reclaim")
    spy = atk.Eavesdropper(rogue, rig).start()
    try:
        assert master.wait_for_slave(5.0)
        master.claim()
        for _ in range(20):
            master.send_heartbeat()
            master.send_command(2.0, deadman=True)
            time.sleep(0.003)
        assert until(lambda: len(spy.on("command")) >= 20)
        first_claim = list(spy.samples)
        assert master.release()
        # a second claim by a new session of the same master id: new key, sequence from 0
        master2 = MasterLink(TransportOptions(rig_id=rig, connect=(ep,)), "m1")
        try:
            assert master2.wait_for_slave(5.0)
            master2.claim()
            master2.send_heartbeat()
            sent = master2.send_command(0.25, deadman=True)
            assert sent.seq == 0
            assert until(lambda: (c := slave.inputs().command) is not None and c.force_cmd_n == 0.25)
            # everything captured during the first claim, tags and all, is refused now
            # (the old claim's token: rejected as not the holder's, and counted)
            rejected = slave.stats()["command"].rejected
            n = len([c for c in first_claim if c.key.endswith("/command")])
            atk.replay(rogue, first_claim)
            assert until(lambda: slave.stats()["command"].rejected >= rejected + n)
            assert slave.inputs().command.force_cmd_n == 0.25
        finally:
            master2.close()
    finally:
        rogue.close()
        master.close()
        slave.close()


def test_a_spoofed_liveliness_token_does_not_keep_a_dead_holder_in_command() -> None:
    ep, rig, slave, master, rogue = _rig(None, "alive")
    try:
        assert master.wait_for_slave(5.0)
        master.claim()
        master.send_heartbeat()
        assert until(lambda: slave.inputs().heartbeat.count >= 1)
        token = rogue.liveliness().declare_token(f"fracture/{rig}/alive/master/m1")  # noqa: F841
        master.session.close()  # the holder's session dies without releasing
        t_dead = time.monotonic()
        # the wire's schema version byte (a constant of the protocol, docs/link.md; not a project code path)
        from teleop.protocol.messages import SCHEMA_VERSION as version
        # heartbeats in its name, untagged, do not refresh the watchdog
        for i in range(20):
            rogue.put(f"fracture/{rig}/heartbeat/master", atk.forge_heartbeat(version, 100 + i, "m1"))
            time.sleep(0.01)
        assert slave.inputs().heartbeat_age_s(time.monotonic()) >= 0.15  # the 50 ms watchdog has fired
        # the claim ends once the holder has been silent for the arbiter's silence bound
        assert until(lambda: slave.inputs().master_id == "", 4.0)
        assert time.monotonic() - t_dead < 3.5
        assert slave.security_counters()["heartbeats_forged"] >= 1
    finally:
        rogue.close()
        master.close()
        slave.close()
