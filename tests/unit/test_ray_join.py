"""Joining a Ray cluster: an address where nothing answers, or a cluster that refuses the client's token,
is one line naming the address and what to set (no cluster is started here)."""

from __future__ import annotations

import socket
import time
from types import SimpleNamespace

import pytest

from dr_bench.experiments.executors import _join_cluster


class AuthenticationError(Exception):
    """Stands in for ray.exceptions.AuthenticationError."""


def _ray(init_error: Exception, calls: list[str]) -> SimpleNamespace:
    def init(**kwargs):
        calls.append("init")
        raise init_error

    return SimpleNamespace(init=init, shutdown=lambda: calls.append("shutdown"),
                           exceptions=SimpleNamespace(AuthenticationError=AuthenticationError))


def test_an_address_where_nothing_listens_is_refused_at_once_without_asking_ray():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed again when the block ends: nothing listens there
    calls: list[str] = []
    started = time.perf_counter()
    with pytest.raises(ValueError, match=f"cannot join the Ray cluster at 127.0.0.1:{port}: nothing answers") as info:
        _join_cluster(_ray(ConnectionError("unreachable"), calls), f"127.0.0.1:{port}")
    assert time.perf_counter() - started < 5 and calls == []
    assert "RAY_AUTH_MODE=token" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("error, reason", [
    (AuthenticationError("Unauthenticated: token mismatch"), "refused this client's authentication"),
    (ConnectionError("Could not find any running Ray instance"), "something answers there but the client could not join"),
])
def test_a_cluster_that_answers_but_refuses_is_one_line_with_the_token_settings(error, reason):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        calls: list[str] = []
        with pytest.raises(ValueError, match=reason) as info:
            _join_cluster(_ray(error, calls), address)
    message = str(info.value)
    assert message.startswith(f"cannot join the Ray cluster at {address}")
    assert "RAY_AUTH_MODE=token" in message and "~/.ray/auth_token" in message and "\n" not in message
    assert calls == ["init", "shutdown"]
