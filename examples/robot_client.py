#!/usr/bin/env python3
"""A minimal robot-side client for cuetrack's robot link (docs/PROTOCOL.md).

Polls the targets every 100 ms (the paper's rate) and stops the robot whenever the
server reports or pushes a safety stop, or the connection is lost.

    python3 examples/robot_client.py --host 127.0.0.1 --port 7700 [--token-file FILE]

With the control token (--token-file, or CUETRACK_TOKEN) it presents it first, so that
clients without it cannot take its place on a full link.
"""
import argparse
import json
import os
import socket
import time


def lines(sock):
    """Yields decoded JSON objects, one per line."""
    buffer = b""
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return
        buffer += chunk
        while b"\n" in buffer:
            line, buffer = buffer.split(b"\n", 1)
            if line.strip():
                yield json.loads(line)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=7700)
    parser.add_argument("--interval-ms", type=int, default=100)
    parser.add_argument("--token-file", help="a file whose first line is the control token")
    args = parser.parse_args()
    token = os.environ.get("CUETRACK_TOKEN")
    if args.token_file:
        with open(args.token_file) as f:
            token = f.readline().strip()
    stopped = True  # fail-safe until the server says otherwise
    with socket.create_connection((args.host, args.port)) as sock:
        if token:
            sock.sendall(json.dumps({"request": "auth", "token": token}).encode() + b"\n")
        sock.sendall(json.dumps({"request": "subscribe", "interval_ms": args.interval_ms}).encode() + b"\n")
        for message in lines(sock):
            kind = message.get("reply")
            if kind in ("safety_event", "safety", "reset"):
                stopped = message["stop"]
                print(time.strftime("%H:%M:%S"), "STOP" if stopped else "clear", message.get("reason", ""))
            elif kind == "targets":
                stopped = message["safety"]["stop"]
                people = ", ".join(f'{t["id"]}@({t["position_m"][0]:.2f},{t["position_m"][1]:.2f})' for t in message["targets"])
                lost = message.get("cameras_lost") or []
                lost_note = f' (cameras lost: {", ".join(lost)})' if lost else ""
                print(f'frame {message["frame"]}: {"STOP " if stopped else ""}{people}{lost_note}')
            elif kind == "authenticated":
                print("control token accepted")
            elif kind == "error":
                print("error:", message["message"])
    print("connection lost: STOP")


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        # Ctrl-C ends the client; the robot it stands for stops.
        print("stopped by Ctrl-C: STOP")
    except OSError as e:
        print(f"cannot reach the tracker: {e}: STOP")
        raise SystemExit(1)
