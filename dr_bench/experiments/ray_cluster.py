"""Joining an existing Ray cluster (``--ray-address``) only where that is safe, and saying in one line why not.

What Ray 2.60 does (tried on a ``ray start --head`` cluster on loopback, docs/cluster.md): ``ray start --head``
turns token authentication on only when a token already exists on the head (``~/.ray/auth_token``, made by
``ray get-auth-token --generate``, or ``RAY_AUTH_TOKEN_PATH`` / ``RAY_AUTH_TOKEN``); without one it warns and
serves anyone who can reach it, on every interface. A client sends a token only with ``RAY_AUTH_MODE=token``;
one without it, or with a wrong token, is retried by Ray's C++ client for 20 s, logging ``InvalidAuthToken``
twenty times, and then gets a ConnectionError that names no cause.

So before ``ray.init`` the cluster's GCS is asked once without a token and once with this client's
(:func:`cluster_auth`): a cluster without authentication is refused unless the caller accepts it
(``insecure``), and a missing or refused token is one line, at once.
"""

from __future__ import annotations

import os
import socket
from typing import Any

_PROBE_SECONDS = 5.0  # to open a connection to a Ray cluster's address, and for each question to its GCS
#: what a client needs to join a cluster with token authentication
RAY_AUTH_HINT = ("a cluster with token authentication takes a client that sets RAY_AUTH_MODE=token and holds the "
                 "head's token: copy its ~/.ray/auth_token to this machine (or set RAY_AUTH_TOKEN_PATH or "
                 "RAY_AUTH_TOKEN)")
INSECURE_HINT = ("start its head with a token (ray get-auth-token --generate on it, then ray start --head), or "
                 "pass --ray-insecure (ray_insecure=True) to submit to it anyway")


def probe(address: str) -> bool:
    """Refuse at once an address where nothing listens: ray.init would retry it for minutes. True when
    something answered there (False: a form Ray resolves itself, such as "auto")."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return False  # "auto" and other forms: Ray resolves them
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=_PROBE_SECONDS).close()
        return True
    except OSError as exc:
        raise ValueError(f"cannot join the Ray cluster at {address}: nothing answers there ({exc.strerror or exc}); "
                         "check the address (the head node's ray start prints it) and that the cluster "
                         f"runs; {RAY_AUTH_HINT}") from None


def cluster_auth(address: str) -> str:
    """How the GCS at ``address`` (``host:port``) answers: ``"open"`` (a client without a token: no
    authentication), ``"token"`` (it refuses a client without one and takes this client's), ``"no token"``
    (it needs one and this client has none), ``"refused"`` (it refuses this client's token) or ``"unknown"``
    (not asked: a ``ray://`` or ``auto`` address, or no GCS answered)."""
    host, sep, port = address.rpartition(":")
    if address.startswith("ray://") or not sep or not port.isdigit():
        return "unknown"
    import grpc  # Ray's own dependency, as the two below
    from ray._private.authentication.grpc_authentication_client_interceptor import (
        _get_authentication_metadata_tuple,
    )
    from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc

    with grpc.insecure_channel(f"{host}:{port}") as channel:
        stub = gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel)

        def refusal(metadata: tuple) -> Any:
            """None when the GCS answers, else the status it gives."""
            try:
                stub.GetClusterId(gcs_service_pb2.GetClusterIdRequest(), timeout=_PROBE_SECONDS, metadata=metadata)
                return None
            except grpc.RpcError as exc:
                return exc.code()

        without = refusal(())
        if without is None:
            return "open"
        if without != grpc.StatusCode.UNAUTHENTICATED:
            return "unknown"
        mine = _get_authentication_metadata_tuple()  # empty unless RAY_AUTH_MODE=token and a token is found
        if not mine:
            return "no token"
        return "token" if refusal(mine) is None else "refused"


def check_cluster_auth(address: str, auth: str, insecure: bool) -> None:
    """Refuse, in one line, to join a cluster at ``address`` that answered ``auth`` (:func:`cluster_auth`)."""
    if auth == "open" and not insecure:
        raise ValueError(f"the Ray cluster at {address} runs without authentication: anyone who can reach it can "
                         f"run code there; {INSECURE_HINT}")
    if auth == "unknown" and not insecure and os.environ.get("RAY_AUTH_MODE", "").lower() != "token":
        raise ValueError(f"cannot tell whether the Ray cluster at {address} uses authentication, and this client "
                         f"sends no token; {RAY_AUTH_HINT}; or pass --ray-insecure (ray_insecure=True)")
    if auth == "no token":
        raise ValueError(f"cannot join the Ray cluster at {address}: it uses token authentication and this client "
                         f"has no token; {RAY_AUTH_HINT}")
    if auth == "refused":
        raise ValueError(f"cannot join the Ray cluster at {address}: it refused this client's token (InvalidAuthToken: "
                         f"not the head's); {RAY_AUTH_HINT}")


def join_cluster(ray: Any, address: str, insecure: bool = False) -> None:
    """``ray.init(address)`` once the cluster answers and its authentication is checked (:func:`check_cluster_auth`),
    with a cluster that cannot be reached or refuses this client as one line."""
    answered = probe(address)
    check_cluster_auth(address, cluster_auth(address) if answered else "unknown", insecure)
    try:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    except Exception as exc:  # noqa: BLE001 - ConnectionError, AuthenticationError, RuntimeError, ...
        ray.shutdown()
        auth = isinstance(exc, getattr(ray.exceptions, "AuthenticationError", ())) or "auth" in str(exc).lower()
        # Ray 2.60 reports a refused token as a ConnectionError after its retries (its log says InvalidAuthToken)
        reason = ("it refused this client's authentication" if auth else
                  "something answers there but the client could not join (a refused token looks like this)"
                  if answered else "it cannot be reached")
        raise ValueError(f"cannot join the Ray cluster at {address}: {reason} ({type(exc).__name__}); check the "
                         f"address and that the cluster runs (ray status on its head node); {RAY_AUTH_HINT}") from None
