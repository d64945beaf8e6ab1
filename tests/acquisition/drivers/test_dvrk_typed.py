"""The typed decoder (``dvrk_typed``) decides every datagram as the codec's own checks do:
the same messages, rejections and counts, well-formed or not."""

from __future__ import annotations

import copy
import json
import math
import random
from typing import Any

import pytest

from acquisition.drivers import dvrk_codec
from acquisition.drivers.dvrk_codec import ParseResult, StreamerParser
from acquisition.fakes.dvrk import streamer_commands
from acquisition.sim import SimulatedClip, simulate_clip
from schemas.conditions import ClipName
from schemas.messages import message_json

ODD_VALUES: list[Any] = [
    None, True, False, 0, 1, -3, 10**30, 10**400, 2.5, -0.0, 1e308, math.nan, math.inf,
    "x", "", [], [1], [True], {"a": 1}, [[1, 0, 0]],
]  # fmt: skip


@pytest.fixture(scope="module")
def clip() -> SimulatedClip:
    return simulate_clip(
        ClipName.parse("C_M1_T1_01"), seed=5, clip_seconds=1.0, image_size=(32, 18)
    )


def _mutate(rng: random.Random, value: Any, depth: int = 0) -> Any:
    """``value`` with one random change somewhere inside it (or unchanged, sometimes)."""
    roll = rng.random()
    if roll < 0.15 or depth > 3:
        return rng.choice(ODD_VALUES)
    if isinstance(value, dict) and value:
        key = rng.choice(sorted(value))
        out = dict(value)
        if roll < 0.3:
            del out[key]
        elif roll < 0.4:
            out["Unknown"] = rng.choice(ODD_VALUES)
        else:
            out[key] = _mutate(rng, value[key], depth + 1)
        return out
    if isinstance(value, list) and value:
        out = list(value)
        if roll < 0.3:
            out.pop(rng.randrange(len(out)))
        elif roll < 0.4:
            out.append(out[-1])
        elif roll < 0.5 and all(isinstance(v, list) for v in out):
            return [[2.0 * x for x in row] for row in out]  # not a rotation
        else:
            i = rng.randrange(len(out))
            out[i] = _mutate(rng, out[i], depth + 1)
        return out
    if isinstance(value, float) and roll < 0.6:
        return rng.choice([int(value), math.nan, 1e300 * 1e10, -value])
    return rng.choice(ODD_VALUES)


def _datagrams(clip: SimulatedClip, seed: int, n: int) -> list[bytes]:
    rng = random.Random(seed)
    out: list[bytes] = []
    for i in range(n):
        version = rng.choice(["2.4", "2.3"])
        commands = streamer_commands(clip.psm, i % 150, 1.0 + i * 0.005, version=version)
        names = list(commands)
        if rng.random() < 0.15:  # a packed datagram (older streamers), maybe with extras
            body = copy.deepcopy(commands)
            if rng.random() < 0.5:
                body["unknown/command"] = {"Position": [1.0]}
            if rng.random() < 0.5:
                name = rng.choice(names)
                body[name] = _mutate(rng, body[name])
            out.append(json.dumps(body).encode())
            continue
        name = rng.choice(names)
        payload = copy.deepcopy(commands[name])
        if rng.random() < 0.6:
            payload = _mutate(rng, payload)
        text = json.dumps({name: payload}).encode()
        roll = rng.random()
        if roll < 0.03:
            text = b"\xef\xbb\xbf" + text  # a byte-order mark
        elif roll < 0.06:
            text += b" x"  # trailing garbage
        elif roll < 0.08:
            text = json.dumps([payload]).encode()  # not an object
        elif roll < 0.09:
            text = b"{}"
        elif roll < 0.10:
            text = text.replace(b"}", b"", 1)  # cut
        else:
            text += b"\n"
        out.append(text)
    return out


def _outcome(parser: StreamerParser, datagrams: list[bytes]) -> list[tuple[Any, ...]]:
    out = []
    for d in datagrams:
        r = ParseResult()
        parser.parse_into(d, r)
        msgs = [(topic, message_json(m)) for topic, m in r.messages]
        out.append((msgs, r.rejected, r.dropped, r.ignored, r.not_provided, r.failed))
    out.append((sorted(parser.heard), sorted(parser.not_provided.items())))
    return out


@pytest.mark.parametrize("seed", range(6))
def test_typed_and_checked_paths_decide_every_datagram_alike(
    clip: SimulatedClip, seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    datagrams = _datagrams(clip, seed, 1500)
    typed = _outcome(StreamerParser(), datagrams)
    monkeypatch.setattr(dvrk_codec, "split_commands", lambda datagram: None)
    checked = _outcome(StreamerParser(), datagrams)
    assert typed == checked
    messages = sum(len(x[0]) for x in typed[:-1])
    rejected = sum(x[1] for x in typed[:-1])
    assert messages > 500 and rejected > 100  # both kinds of input were there
    assert not any(x[5] for x in typed[:-1])  # and the parser itself never failed


def test_the_streamers_own_datagrams_take_the_typed_path(
    clip: SimulatedClip, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[str] = []
    checked = dvrk_codec.parse_payload

    def counting(command: str, payload: Any) -> Any:
        calls.append(command)
        return checked(command, payload)

    monkeypatch.setattr(dvrk_codec, "parse_payload", counting)
    parser = StreamerParser()
    got = 0
    for i in range(20):
        for name, payload in streamer_commands(clip.psm, i, 1.0 + 0.005 * i).items():
            got += len(parser.parse(json.dumps({name: payload}).encode() + b"\n").messages)
    assert got == 20 * 7 and calls == []  # every command but the two never serialised
