"""Joining a Ray cluster: an address where nothing answers, a cluster without authentication, a missing or refused
token, or a cluster that refuses the client, is one line naming the address and what to do (no cluster is
started here: a stand-in GCS answers the question the kit asks before ray.init)."""

from __future__ import annotations

import socket
import time
from concurrent import futures
from types import SimpleNamespace

import pytest

pytest.importorskip("ray")  # the ray extra (which brings grpc)

import grpc  # noqa: E402
from ray._private.authentication import grpc_authentication_client_interceptor as client_auth
from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc  # noqa: E402

from dr_bench.experiments import ray_cluster
from dr_bench.experiments.ray_cluster import check_cluster_auth, cluster_auth, join_cluster

TOKEN = "0123456789abcdef" * 4


class AuthenticationError(Exception):
    """Stands in for ray.exceptions.AuthenticationError."""


def _ray(init_error: Exception | None, calls: list[str]) -> SimpleNamespace:
    def init(**kwargs):
        calls.append("init")
        if init_error is not None:
            raise init_error

    return SimpleNamespace(init=init, shutdown=lambda: calls.append("shutdown"),
                           exceptions=SimpleNamespace(AuthenticationError=AuthenticationError))


class _Gcs(gcs_service_pb2_grpc.NodeInfoGcsServiceServicer):
    """Answers GetClusterId as a Ray 2.60 head does: to anyone (no token on the head), or only with its token."""

    def __init__(self, token: str | None) -> None:
        self.token = token

    def GetClusterId(self, request, context):  # noqa: N802 - gRPC's name
        if self.token is not None and dict(context.invocation_metadata()).get("authorization") != f"Bearer {self.token}":
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "InvalidAuthToken: Authentication token is missing or incorrect")
        return gcs_service_pb2.GetClusterIdReply()


@pytest.fixture(params=[None, TOKEN], ids=["open", "token"])
def gcs(request):
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=2))
    gcs_service_pb2_grpc.add_NodeInfoGcsServiceServicer_to_server(_Gcs(request.param), server)
    port = server.add_insecure_port("127.0.0.1:0")
    server.start()
    yield f"127.0.0.1:{port}", request.param
    server.stop(None)


@pytest.mark.parametrize("sent", [None, TOKEN, "wrong" * 8])
def test_the_cluster_is_asked_whether_it_takes_a_client_without_a_token_and_this_ones(gcs, monkeypatch, sent):
    address, token = gcs
    monkeypatch.setattr(client_auth, "_get_authentication_metadata_tuple",
                        lambda: (("authorization", f"Bearer {sent}"),) if sent else ())
    expected = "open" if token is None else "no token" if sent is None else "token" if sent == token else "refused"
    assert cluster_auth(address) == expected


@pytest.mark.parametrize("auth, insecure, message", [
    ("open", False, "runs without authentication: anyone who can reach it can run code there; start its head with "
                    "a token (ray get-auth-token --generate on it, then ray start --head), or pass --ray-insecure"),
    ("no token", True, "it uses token authentication and this client has no token; a cluster with token "
                       "authentication takes a client that sets RAY_AUTH_MODE=token"),
    ("refused", True, "it refused this client's token (InvalidAuthToken: not the head's)"),
    ("unknown", False, "cannot tell whether the Ray cluster at HOST:1 uses authentication"),
])
def test_a_cluster_that_is_not_safe_to_join_is_refused_in_one_line(monkeypatch, auth, insecure, message):
    monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    with pytest.raises(ValueError, match="HOST:1") as info:
        check_cluster_auth("HOST:1", auth, insecure)
    assert message in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("auth, insecure, mode", [("open", True, None), ("token", False, None),
                                                   ("unknown", False, "token"), ("unknown", True, None)])
def test_a_cluster_that_is_safe_to_join_or_accepted_as_insecure_is_joined(monkeypatch, auth, insecure, mode):
    if mode is None:
        monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    else:
        monkeypatch.setenv("RAY_AUTH_MODE", mode)
    check_cluster_auth("HOST:1", auth, insecure)


def test_an_address_where_nothing_listens_is_refused_at_once_without_asking_ray():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed again when the block ends: nothing listens there
    calls: list[str] = []
    started = time.perf_counter()
    with pytest.raises(ValueError, match=f"cannot join the Ray cluster at 127.0.0.1:{port}: nothing answers") as info:
        join_cluster(_ray(ConnectionError("unreachable"), calls), f"127.0.0.1:{port}")
    assert time.perf_counter() - started < 5 and calls == []
    assert "RAY_AUTH_MODE=token" in str(info.value) and "\n" not in str(info.value)


def test_a_wrong_token_is_refused_before_ray_init_retries_it(gcs, monkeypatch):
    address, token = gcs
    if token is None:
        pytest.skip("a cluster without a token refuses none")
    monkeypatch.setattr(client_auth, "_get_authentication_metadata_tuple", lambda: (("authorization", "Bearer x"),))
    calls: list[str] = []
    with pytest.raises(ValueError, match="refused this client's token"):
        join_cluster(_ray(None, calls), address)
    assert calls == []  # Ray's client would have retried for 20 s, logging InvalidAuthToken 20 times


@pytest.mark.parametrize("error, reason", [
    (AuthenticationError("Unauthenticated: token mismatch"), "refused this client's authentication"),
    (ConnectionError("Could not find any running Ray instance"), "something answers there but the client could not join"),
])
def test_a_cluster_that_answers_but_refuses_is_one_line_with_the_token_settings(monkeypatch, error, reason):
    monkeypatch.setattr(ray_cluster, "cluster_auth", lambda address: "token")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        calls: list[str] = []
        with pytest.raises(ValueError, match=reason) as info:
            join_cluster(_ray(error, calls), address)
    message = str(info.value)
    assert message.startswith(f"cannot join the Ray cluster at {address}")
    assert "RAY_AUTH_MODE=token" in message and "~/.ray/auth_token" in message and "\n" not in message
    assert calls == ["init", "shutdown"]
