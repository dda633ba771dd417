#!/usr/bin/env python3
"""A TCP relay that delays every chunk by a fixed time plus jitter, both ways.

For kernels without netem: `tests/netns/nodes.sh` puts one in front of the tracker for
each node. Order is kept (a chunk never overtakes the one before it), so jitter only
delays, as on a real link carrying one TCP stream.

    delay_relay.py LISTEN_HOST LISTEN_PORT TARGET_HOST TARGET_PORT DELAY_MS JITTER_MS
"""
import asyncio
import random
import sys


async def pipe(reader, writer, delay_s, jitter_s):
    loop = asyncio.get_running_loop()
    queue = asyncio.Queue()

    async def send():
        while True:
            due, data = await queue.get()
            if data is None:
                break
            wait = due - loop.time()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
        writer.close()

    sender = asyncio.create_task(send())
    last = 0.0
    try:
        while True:
            data = await reader.read(65536)
            if not data:
                break
            due = max(last, loop.time() + delay_s + random.uniform(0, jitter_s))
            last = due
            await queue.put((due, data))
    except (ConnectionError, OSError):
        pass
    await queue.put((0.0, None))
    try:
        await sender
    except (ConnectionError, OSError):
        pass


async def main():
    host, port, target_host, target_port, delay_ms, jitter_ms = sys.argv[1:7]
    delay_s, jitter_s = float(delay_ms) / 1e3, float(jitter_ms) / 1e3

    async def handle(client_reader, client_writer):
        try:
            server_reader, server_writer = await asyncio.open_connection(
                target_host, int(target_port)
            )
        except OSError:
            client_writer.close()
            return
        await asyncio.gather(
            pipe(client_reader, server_writer, delay_s, jitter_s),
            pipe(server_reader, client_writer, delay_s, jitter_s),
        )

    server = await asyncio.start_server(handle, host, int(port))
    async with server:
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main())
