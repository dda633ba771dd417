#!/usr/bin/env python3
"""A UDP relay that delays every datagram by a fixed time plus jitter, both ways.

For kernels without netem: `tests/netns/nodes.sh` puts one in front of the tracker for
each node (node traffic is QUIC, on UDP). Each client address gets its own socket towards
the target, so the target sees one peer per client. Order is kept (a datagram never
overtakes the one before it in its direction), so jitter only delays.

    delay_relay.py LISTEN_HOST LISTEN_PORT TARGET_HOST TARGET_PORT DELAY_MS JITTER_MS
"""
import asyncio
import random
import socket
import sys


class Delayed:
    """Sends datagrams through `send` after the delay, in the order they came."""

    def __init__(self, send, delay_s, jitter_s):
        self.loop = asyncio.get_running_loop()
        self.send, self.delay_s, self.jitter_s = send, delay_s, jitter_s
        self.queue = asyncio.Queue()
        self.last = 0.0
        self.task = asyncio.ensure_future(self.run())

    def put(self, data):
        due = max(self.last, self.loop.time() + self.delay_s + random.uniform(0, self.jitter_s))
        self.last = due
        self.queue.put_nowait((due, data))

    async def run(self):
        while True:
            due, data = await self.queue.get()
            wait = due - self.loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            # Everything due by now goes at once: one timer per burst, not per datagram.
            batch = [data]
            while not self.queue.empty() and self.queue._queue[0][0] <= self.loop.time():
                batch.append(self.queue.get_nowait()[1])
            for data in batch:
                try:
                    self.send(data)
                except OSError:
                    pass


class Back(asyncio.DatagramProtocol):
    """One client's socket towards the target; replies go back to the client, delayed."""

    def __init__(self, to_client):
        self.to_client = to_client

    def datagram_received(self, data, addr):
        self.to_client.put(data)


class Front(asyncio.DatagramProtocol):
    def __init__(self, target, delay_s, jitter_s):
        self.target, self.delay_s, self.jitter_s = target, delay_s, jitter_s
        self.clients = {}

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        client = self.clients.get(addr)
        if client is None:
            client = {"pending": []}
            self.clients[addr] = client
            asyncio.ensure_future(self.open(addr, client))
        if "to_target" in client:
            client["to_target"].put(data)
        else:
            client["pending"].append(data)

    async def open(self, addr, client):
        loop = asyncio.get_running_loop()
        to_client = Delayed(
            lambda data: self.transport.sendto(data, addr), self.delay_s, self.jitter_s
        )
        transport, _ = await loop.create_datagram_endpoint(
            lambda: Back(to_client), remote_addr=self.target
        )
        big_buffers(transport)
        client["to_target"] = Delayed(transport.sendto, self.delay_s, self.jitter_s)
        for data in client.pop("pending"):
            client["to_target"].put(data)


def big_buffers(transport):
    """Room for bursts: a relay that falls behind must not drop what it was given."""
    sock = transport.get_extra_info("socket")
    for option in (socket.SO_RCVBUF, socket.SO_SNDBUF):
        sock.setsockopt(socket.SOL_SOCKET, option, 8 << 20)


async def main():
    host, port, target_host, target_port, delay_ms, jitter_ms = sys.argv[1:7]
    delay_s, jitter_s = float(delay_ms) / 1e3, float(jitter_ms) / 1e3
    loop = asyncio.get_running_loop()
    transport, _ = await loop.create_datagram_endpoint(
        lambda: Front((target_host, int(target_port)), delay_s, jitter_s),
        local_addr=(host, int(port)),
    )
    big_buffers(transport)
    await asyncio.Event().wait()


if __name__ == "__main__":
    asyncio.run(main())
