"""A real OPC UA client session against the daemon (asyncua from PyPI), for tests/opcua.rs.

Usage: session.py URL PKI_DIR USER PASSWORD WORK_DIR

Tries the security defaults the way a plant's tools would, then browses, reads, subscribes
and calls methods. Prints one JSON object: what each step saw. The Rust test judges it.
"""

import asyncio
import json
import shutil
import sys
import time
from pathlib import Path

from asyncua import Client, ua
from asyncua.crypto import cert_gen, security_policies
from cryptography.x509.oid import ExtendedKeyUsageOID

NS_URI = "urn:superpose:vision"
APP_URI = "urn:superpose-test:client"


async def make_cert(work: Path, name: str) -> tuple[Path, Path]:
    key, cert = work / f"{name}.pem", work / f"{name}.der"
    key.unlink(missing_ok=True)
    cert.unlink(missing_ok=True)
    await cert_gen.setup_self_signed_certificate(
        key,
        cert,
        APP_URI,
        "localhost",
        [ExtendedKeyUsageOID.CLIENT_AUTH],
        {"countryName": "DE", "organizationName": "superpose tests", "commonName": name},
    )
    return key, cert


def secured(url: str, key: Path, cert: Path, user=None, password=None) -> Client:
    c = Client(url, timeout=10)
    c.application_uri = APP_URI
    if user is not None:
        c.set_user(user)
        c.set_password(password)
    return c


async def connect_secured(c: Client, key: Path, cert: Path) -> None:
    await c.set_security(
        security_policies.SecurityPolicyBasic256Sha256,
        str(cert),
        str(key),
        mode=ua.MessageSecurityMode.SignAndEncrypt,
    )
    await c.connect()


async def refused(make_and_connect) -> str:
    """The error name if connecting fails, "" if it was let in."""
    c = None
    try:
        c = await make_and_connect()
    except Exception as e:  # noqa: BLE001 - any refusal is what is looked for
        return type(e).__name__ + ": " + str(e)[:160]
    try:
        await c.disconnect()
    except Exception:  # noqa: BLE001
        pass
    return ""


async def browse(node, ns: int, prefix: str, out: dict) -> None:
    for child in await node.get_children():
        bn = await child.read_browse_name()
        if bn.NamespaceIndex != ns:
            continue
        path = f"{prefix}/{bn.Name}"
        cls = await child.read_node_class()
        out[path] = cls.name
        if cls == ua.NodeClass.Object:
            await browse(child, ns, path, out)


async def child(root, ns: int, path: str):
    return await root.get_child([f"{ns}:{p}" for p in path.split("/")])


async def wait_command(root, ns: int, cid: int, timeout_s: float = 20.0) -> str:
    last_id = await child(root, ns, "Commands/LastCommandId")
    last = await child(root, ns, "Commands/LastCommandResult")
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if await last_id.read_value() == cid:
            r = await last.read_value()
            if r != "pending":
                return r
        await asyncio.sleep(0.05)
    return "timeout"


class Changes:
    def __init__(self):
        self.values = []

    def datachange_notification(self, node, val, data):
        self.values.append(val)


async def main() -> None:
    url, pki, user, password, work = sys.argv[1:6]
    pki, work = Path(pki), Path(work)
    report: dict = {}

    # 1. Without security: no endpoint for it by default.
    async def plain():
        c = Client(url, timeout=10)
        await c.connect()
        return c

    report["none_refused"] = await refused(plain)

    # 2. A certificate the server does not know: refused, and put in rejected/ for the
    #    integrator.
    key_a, cert_a = await make_cert(work, "untrusted")

    async def untrusted():
        c = secured(url, key_a, cert_a)
        await connect_secured(c, key_a, cert_a)
        return c

    report["untrusted_refused"] = await refused(untrusted)
    rejected = sorted((pki / "rejected").glob("*.der"))
    report["rejected_dir"] = [p.name for p in rejected]

    # 3. The integrator trusts it (moves it from rejected/ to trusted/): anonymous reads,
    #    may not call.
    for p in rejected:
        shutil.move(p, pki / "trusted" / p.name)
    key_b, cert_b = key_a, cert_a

    c = secured(url, key_b, cert_b)
    await connect_secured(c, key_b, cert_b)
    try:
        ns = await c.get_namespace_index(NS_URI)
        root = await c.nodes.objects.get_child([f"{ns}:Superpose"])
        tree: dict = {}
        await browse(root, ns, "Superpose", tree)
        report["tree"] = tree
        values = {}
        for p in [
            "VisionStateMachine/CurrentState",
            "VisionStateMachine/PipelineState",
            "ResultManagement/LatestResult/IsValid",
            "ResultManagement/LatestResult/ResultId",
            "ResultManagement/LatestResult/Confidence",
            "ResultManagement/LatestResult/PositionCameraMm",
            "ResultManagement/LatestResult/OrientationCamera",
            "ResultManagement/LatestResult/ResultJson",
            "Faults/ErrorCode",
            "Statistics/FramesProcessed",
        ]:
            dv = await (await child(root, ns, p)).read_data_value()
            values[p] = {"value": dv.Value.Value, "status": dv.StatusCode.name}
        report["anonymous_values"] = values
        base = await (await child(root, ns, "ResultManagement/LatestResult/PositionBaseMm")).read_data_value(raise_on_bad_status=False)
        report["base_status"] = base.StatusCode.name
        cmds = await child(root, ns, "Commands")
        try:
            await cmds.call_method(f"{ns}:Reregister")
            report["anonymous_call"] = "allowed"
        except ua.UaStatusCodeError as e:
            report["anonymous_call"] = type(e).__name__

        # A subscription: the result id moves while the part is tracked.
        handler = Changes()
        sub = await c.create_subscription(100, handler)
        await sub.subscribe_data_change(await child(root, ns, "ResultManagement/LatestResult/ResultId"))
        await asyncio.sleep(1.5)
        await sub.delete()
        report["subscription_values"] = handler.values
    finally:
        await c.disconnect()

    # 4. A wrong password.
    async def wrong():
        c = secured(url, key_b, cert_b, user, password + "x")
        await connect_secured(c, key_b, cert_b)
        return c

    report["wrong_password_refused"] = await refused(wrong)

    # 5. The user: methods, answered through the worker.
    c = secured(url, key_b, cert_b, user, password)
    await connect_secured(c, key_b, cert_b)
    try:
        ns = await c.get_namespace_index(NS_URI)
        root = await c.nodes.objects.get_child([f"{ns}:Superpose"])
        cmds = await child(root, ns, "Commands")
        t0 = time.monotonic()
        cid = await cmds.call_method(f"{ns}:Reregister")
        report["reregister"] = {"id": cid, "result": await wait_command(root, ns, cid)}
        report["reregister"]["seconds"] = round(time.monotonic() - t0, 3)
        cid = await cmds.call_method(
            f"{ns}:Enroll", ua.Variant(9000, ua.VariantType.UInt16), ua.Variant(9000, ua.VariantType.UInt16)
        )
        report["enroll_outside"] = {"id": cid, "result": await wait_command(root, ns, cid)}
        recipes = await child(root, ns, "RecipeManagement")
        cid = await recipes.call_method(f"{ns}:SelectRecipe", ua.Variant(7, ua.VariantType.UInt16))
        report["recipe_7"] = {"id": cid, "result": await wait_command(root, ns, cid)}
        try:
            await cmds.call_method(f"{ns}:Enroll", ua.Variant("x", ua.VariantType.String), ua.Variant(1, ua.VariantType.UInt16))
            report["enroll_bad_argument"] = "accepted"
        except ua.UaStatusCodeError as e:
            report["enroll_bad_argument"] = type(e).__name__
        # Trigger mode: a trigger is answered when it has run on a frame after it.
        cid = await cmds.call_method(f"{ns}:SetTriggerMode", True)
        report["trigger_mode"] = await wait_command(root, ns, cid)
        cid = await cmds.call_method(f"{ns}:Trigger", ua.Variant(5, ua.VariantType.UInt16))
        report["trigger"] = {"result": await wait_command(root, ns, cid)}
        for name in ["Done", "Id", "Outcome", "Found"]:
            report["trigger"][name] = await (await child(root, ns, f"Trigger/{name}")).read_value()
        report["trigger"]["state"] = await (
            await child(root, ns, "VisionStateMachine/PipelineState")
        ).read_value()
        cid = await cmds.call_method(f"{ns}:SetTriggerMode", False)
        report["continuous_mode"] = await wait_command(root, ns, cid)
        # Tracking again after the re-registration: a valid pose.
        valid = await child(root, ns, "ResultManagement/LatestResult/IsValid")
        end = time.monotonic() + 20
        report["valid_after"] = False
        while time.monotonic() < end:
            if await valid.read_value():
                report["valid_after"] = True
                break
            await asyncio.sleep(0.05)
    finally:
        await c.disconnect()

    print(json.dumps(report, default=str))


asyncio.run(main())
