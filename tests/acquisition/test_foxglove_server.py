"""Foxglove while recording: a WebSocket client subscribes to the force and camera channels of
a live simulated recording and decodes what it receives with the advertised schemas."""

from __future__ import annotations

import base64
import json
import re
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import foxglove
import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from acquisition.fakes.rig import SimulatedRig
from acquisition.foxglove_server import FoxgloveBridge
from acquisition.recorder import Recorder, record_session
from acquisition.subscription import Subscription
from schemas import topics
from schemas.messages import MESSAGE_TYPES, WrenchSample
from tests.acquisition.test_recorder import CLIP, read_counts, tiny_rig
from tests.acquisition.ws_client import FoxgloveClient, MessageData

WANTED = (topics.FORCE, topics.CAMERA_IMAGE)


@pytest.fixture(scope="module", autouse=True)
def sdk_runtime() -> None:
    """The SDK starts one runtime per process (its socket pair lives until exit): start it
    before the per-test leak check, so the check sees only what a test leaves behind."""
    foxglove.start_server(port=0, context=foxglove.Context()).stop()


UNKNOWN_CHANNEL = re.compile(r"Unknown channel ID: (\d+)")
"""The SDK's status when a subscription names a channel it has not yet recorded as advertised
to this client: it sends the advertisement first and records it after, so a quick client can
subscribe in between. A client (the Foxglove app too) subscribes again."""


def _collect(bridge: FoxgloveBridge, out: dict[str, Any], done: threading.Event) -> None:
    """Connect, subscribe to the wanted topics as they are advertised, keep a few messages."""
    try:
        bridge.serving.wait(10)
        with FoxgloveClient("127.0.0.1", bridge.bound_port) as client:
            subscribed: dict[int, int] = {}  # subscription id -> channel id
            got: dict[str, list[bytes]] = {t: [] for t in WANTED}
            next_id = 1

            def subscribe(cid: int) -> None:
                nonlocal next_id
                subscribed[next_id] = cid
                sub = {"id": next_id, "channelId": cid}
                client.send_json({"op": "subscribe", "subscriptions": [sub]})
                next_id += 1

            while not all(len(v) >= 3 for v in got.values()):
                msg = client.recv()
                if isinstance(msg, str):
                    refused = UNKNOWN_CHANNEL.search(msg)
                    if refused is not None and int(refused[1]) in client.channels:
                        cid = int(refused[1])
                        subscribed = {s: c for s, c in subscribed.items() if c != cid}
                        time.sleep(0.05)
                        subscribe(cid)
                    for cid, ch in client.channels.items():
                        if ch["topic"] in WANTED and cid not in subscribed.values():
                            subscribe(cid)
                elif isinstance(msg, MessageData) and msg.subscription_id in subscribed:
                    topic = client.channels[subscribed[msg.subscription_id]]["topic"]
                    got[topic].append(msg.payload)
            out["channels"] = {ch["topic"]: ch for ch in client.channels.values()}
            out["messages"] = got
    except Exception as exc:  # reported by the test
        out["error"] = repr(exc)
    finally:
        done.set()


def _protobuf_class(channel: dict[str, Any]) -> Any:
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def test_client_receives_force_and_camera_decoded_by_advertised_schemas(tmp_path: Path) -> None:
    bridge = FoxgloveBridge(port=0)
    out: dict[str, Any] = {}
    done = threading.Event()
    client = threading.Thread(target=_collect, args=(bridge, out, done), daemon=True)
    client.start()

    def stop_when_done(recorder: Recorder) -> Any:
        threading.Thread(
            target=lambda: (done.wait(20), recorder.stop_event.set()), daemon=True
        ).start()
        return _Nothing()

    with SimulatedRig(CLIP, 7, tiny_rig(), (160, 90), free_ports=True, clip_seconds=2.0) as sim:
        result = record_session(
            sim.rig_config,
            clip=CLIP,
            out_dir=tmp_path,
            duration_s=20.0,
            geometry=sim.clip.geometry,
            simulated=True,
            simulation_truth=sim.truth,
            handle_signals=False,
            attach=[bridge.attach, stop_when_done],
        )
    client.join(5)
    assert "error" not in out, out.get("error")
    channels = out["channels"]
    force_ch = channels[topics.FORCE]
    assert force_ch["encoding"] == "json" and force_ch["schemaEncoding"] == "jsonschema"
    assert force_ch["schemaName"] == WrenchSample.schema_name
    schema = json.loads(force_ch["schema"])
    for payload in out["messages"][topics.FORCE]:
        doc = json.loads(payload)
        jsonschema.validate(doc, schema)
        WrenchSample.model_validate(doc)
    cam_ch = channels[topics.CAMERA_IMAGE]
    assert cam_ch["encoding"] == "protobuf" and cam_ch["schemaName"] == "foxglove.CompressedImage"
    image_cls = _protobuf_class(cam_ch)
    for payload in out["messages"][topics.CAMERA_IMAGE]:
        img = image_cls.FromString(payload)
        assert img.format == "png"
        frame = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
        assert frame.shape == (90, 160, 3)
    # the viewer's tap never cost the session a sample
    assert all(s.dropped == 0 for s in result.streams)
    assert read_counts(result.path) == result.written


class _Nothing:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def test_subscription_drops_oldest_and_counts() -> None:
    sub: Subscription[int] = Subscription("written", max_batches=3)
    for i in range(5):
        sub.offer([i, i])
    assert [list(b) for b in sub.take(0)] == [[2, 2], [3, 3], [4, 4]]
    assert (sub.dropped_batches, sub.dropped_items, sub.offered_batches) == (2, 4, 5)
    sub.close()
    sub.offer([9])
    assert sub.take(1.0) == [] and sub.closed


def test_shipped_layout_names_topics_and_fields_of_the_session() -> None:
    layout_path = Path(__file__).parents[2] / "acquisition" / "rigs" / "foxglove-layout.json"
    layout = json.loads(layout_path.read_text())
    configs = layout["configById"]
    kinds = {key.split("!")[0] for key in configs}
    assert {"Image", "Plot", "RawMessages"} <= kinds
    seen: set[str] = set()
    for key, config in configs.items():
        refs = [p["value"] for p in config.get("paths", [])]
        refs += [config["topicPath"]] if "topicPath" in config else []
        refs += [config["imageMode"]["imageTopic"]] if "imageMode" in config else []
        for ref in refs:
            topic, _, field = ref.partition(".")
            assert topic in topics.TOPIC_SPECS, (key, ref)
            seen.add(topic)
            name = topics.TOPIC_SPECS[topic].schema_name
            if field:
                model = MESSAGE_TYPES[name]
                assert field.split("[")[0] in model.model_fields, (key, ref)
    assert {topics.FORCE, topics.ESTIMATE, topics.CAMERA_IMAGE, topics.DIAGNOSTICS} <= seen


def test_acq_record_foxglove_serves_and_says_where(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from cli.app import app

    args = ["record", "--simulated", "--clip", CLIP.name, "--duration", "1.0", "--quiet"]
    args += ["--out", str(tmp_path), "--size", "160x90", "--foxglove", "0"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "Foxglove: ws://127.0.0.1:" in result.output
    assert (tmp_path / f"{CLIP.name}.mcap").exists()
