"""An OPC UA client as a line's SCADA would be one, for scripts/cells_load.sh: anonymous over
the None endpoint, a subscription on every LatestResult variable at 100 ms and a read of
ResultJson ten times a second, until SIGTERM; then prints how many notifications and reads it
got. Usage: opcua_watch.py URL"""

import asyncio
import signal
import sys

from asyncua import Client


class Count:
    def __init__(self):
        self.n = 0

    def datachange_notification(self, node, val, data):
        self.n += 1


async def main(url: str) -> None:
    stop = asyncio.Event()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set)
    async with Client(url, timeout=10) as c:
        ns = await c.get_namespace_index("urn:superpose:vision")
        latest = await c.nodes.objects.get_child(
            [f"{ns}:Superpose", f"{ns}:ResultManagement", f"{ns}:LatestResult"]
        )
        count = Count()
        sub = await c.create_subscription(100, count)
        await sub.subscribe_data_change(await latest.get_children())
        json = await latest.get_child([f"{ns}:ResultJson"])
        reads = 0
        while not stop.is_set():
            await json.read_data_value(raise_on_bad_status=False)
            reads += 1
            try:
                await asyncio.wait_for(stop.wait(), 0.1)
            except asyncio.TimeoutError:
                pass
        print(f"opcua_watch: {count.n} notifications, {reads} reads")


asyncio.run(main(sys.argv[1]))
