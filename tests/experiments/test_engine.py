"""The Dask engine's own errors."""

import pytest

from tagloc.errors import ConfigError
from tagloc.experiments import engine


def test_unreachable_scheduler_is_a_one_line_config_error(monkeypatch):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nobody listens there once the socket closes
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(ConfigError, match=f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}") as info:
        with engine.dask_client(f"tcp://127.0.0.1:{port}", progress=False):
            pass
    assert "\n" not in str(info.value)


def test_workers_must_be_positive():
    with pytest.raises(ConfigError, match="--workers must be >= 1"):
        with engine.dask_client(workers=0, progress=False):
            pass
