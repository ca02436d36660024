#!/usr/bin/env python3
"""A TCP relay that delays each direction by a random time, in order.

For links where the kernel has no `tc netem`: every chunk read from one
side is written to the other after `delay_ms +- jitter_ms` (uniform),
never before the chunk ahead of it (TCP is a byte stream). Packet loss
cannot be emulated above TCP and is not.

    python tools/delay_relay.py LISTEN_PORT TARGET_HOST:PORT [--delay-ms 20] [--jitter-ms 10]
"""

import argparse
import asyncio
import random
import time


async def pump(reader, writer, delay_s, jitter_s, rng):
    queue = asyncio.Queue()

    async def deliver():
        while True:
            due, data = await queue.get()
            if data is None:
                break
            wait = due - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
        writer.close()

    task = asyncio.create_task(deliver())
    last_due = 0.0
    while True:
        data = await reader.read(65536)
        if not data:
            break
        due = max(last_due, time.monotonic() + delay_s + rng.uniform(-jitter_s, jitter_s))
        last_due = due
        await queue.put((due, data))
    await queue.put((0.0, None))
    await task


async def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("listen_port", type=int)
    ap.add_argument("target")
    ap.add_argument("--listen-host", default="127.0.0.1")
    ap.add_argument("--delay-ms", type=float, default=20.0)
    ap.add_argument("--jitter-ms", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    host, port = args.target.rsplit(":", 1)
    rng = random.Random(args.seed)
    d, j = args.delay_ms / 1e3, args.jitter_ms / 1e3

    async def handle(client_r, client_w):
        try:
            server_r, server_w = await asyncio.open_connection(host, int(port))
        except OSError:
            client_w.close()
            return
        await asyncio.gather(
            pump(client_r, server_w, d, j, rng), pump(server_r, client_w, d, j, rng), return_exceptions=True
        )

    server = await asyncio.start_server(handle, args.listen_host, args.listen_port)
    async with server:
        await server.serve_forever()


if __name__ == "__main__":
    asyncio.run(main())
