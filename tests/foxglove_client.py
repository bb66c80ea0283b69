#!/usr/bin/env python3
"""A Foxglove WebSocket client for the bridge's tests: it speaks the
`foxglove.websocket.v1` subprotocol with the `websockets` package (PyPI),
independent of the Rust code that serves it.

    watch URL SECONDS [TOPIC...]
        Connects, takes the serverInfo and the advertisement, subscribes to
        the TOPICs (every advertised topic when none is named), decodes
        every message for SECONDS and prints one JSON object: the server
        info, the advertised channels (with their schemas), the local port,
        and per topic each message's log time, receive time and cycle
        (`seq`, else `state_seq`), plus the first message whole.

    stall URL SECONDS
        A viewer that stops reading: a small receive buffer, subscribes to
        every topic, then reads nothing for SECONDS, then reads what
        arrives for one second and closes. Prints its local port and what
        it received.

    python3 -m pip install websockets==15.0.1
"""

import json
import socket
import struct
import sys
import time
from urllib.parse import urlparse

try:
    from websockets.sync.client import connect
except ImportError:
    sys.exit("the Python package 'websockets' is missing: python3 -m pip install websockets==15.0.1")

SUBPROTOCOL = "foxglove.websocket.v1"


def open_ws(url, rcvbuf=None, max_queue=16):
    u = urlparse(url)
    sock = socket.socket(socket.AF_INET6 if ":" in (u.hostname or "") else socket.AF_INET)
    if rcvbuf is not None:
        # Before connect, so the TCP window is small from the start.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.connect((u.hostname, u.port))
    ws = connect(url, sock=sock, subprotocols=[SUBPROTOCOL], max_size=2**24, max_queue=max_queue)
    if ws.subprotocol != SUBPROTOCOL:
        sys.exit(f"the server chose subprotocol {ws.subprotocol!r}")
    return ws, sock.getsockname()[1]


def hello(ws):
    """The serverInfo and advertise ops the server sends first."""
    info = json.loads(ws.recv(timeout=10))
    if info.get("op") != "serverInfo":
        sys.exit(f"first message is not serverInfo: {info}")
    adv = json.loads(ws.recv(timeout=10))
    if adv.get("op") != "advertise":
        sys.exit(f"second message is not advertise: {adv}")
    return info, adv["channels"]


def subscribe(ws, channels, topics):
    subs = {}
    for i, ch in enumerate(c for c in channels if not topics or c["topic"] in topics):
        subs[i] = ch["topic"]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": ch["id"]}]}))
    return subs


def decode(data):
    """messageData: opcode 1, u32 subscription id, u64 log time, payload."""
    if data[0] != 1:
        return None
    sub, log_time = struct.unpack_from("<IQ", data, 1)
    return sub, log_time, json.loads(data[13:])


def watch(url, seconds, topics):
    ws, port = open_ws(url)
    info, channels = hello(ws)
    subs = subscribe(ws, channels, topics)
    out = {
        "server_info": info,
        "channels": channels,
        "port": port,
        "messages": {t: [] for t in subs.values()},
        "first": {},
        "status": [],
    }
    start = time.monotonic()
    end = start + seconds
    while (left := end - time.monotonic()) > 0:
        try:
            m = ws.recv(timeout=left)
        except TimeoutError:
            break
        now = time.monotonic()
        if isinstance(m, str):
            out["status"].append(json.loads(m))
            continue
        d = decode(m)
        if d is None:
            continue
        sub, log_time, body = d
        topic = subs[sub]
        out["first"].setdefault(topic, body)
        cycle = body.get("seq", body.get("state_seq"))
        out["messages"][topic].append([log_time, now - start, cycle])
    out["seconds"] = time.monotonic() - start
    ws.close()
    json.dump(out, sys.stdout)


def stall(url, seconds):
    ws, port = open_ws(url, rcvbuf=16 * 1024, max_queue=4)
    _, channels = hello(ws)
    subscribe(ws, channels, [])
    time.sleep(seconds)  # reads nothing: the server's queue for it fills
    got = 0
    end = time.monotonic() + 1.0
    while (left := end - time.monotonic()) > 0:
        try:
            ws.recv(timeout=left)
            got += 1
        except TimeoutError:
            break
    ws.close()
    json.dump({"port": port, "received_after": got}, sys.stdout)


def main():
    a = sys.argv[1:]
    if len(a) >= 3 and a[0] == "watch":
        watch(a[1], float(a[2]), a[3:])
    elif len(a) == 3 and a[0] == "stall":
        stall(a[1], float(a[2]))
    else:
        sys.exit("usage: foxglove_client.py watch URL SECONDS [TOPIC...] | stall URL SECONDS")


if __name__ == "__main__":
    main()
