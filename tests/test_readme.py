"""The README's Python examples run as written (keep the README true)."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(tmp_path))
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2
    spaces = []
    for code in blocks:
        namespace: dict = {"__name__": "readme"}
        exec(compile(code, str(README), "exec"), namespace)
        spaces.append(namespace)
    solver_ns = next(ns for ns in spaces if "table" in ns)
    assert solver_ns["res"].car_body_acc_front.shape == (12,)
    assert abs(solver_ns["table"].summary()["comfort"]["100"]["20"] - 0.032) < 0.005
    env_ns = next(ns for ns in spaces if "env" in ns)
    assert env_ns["frame"].ndim == 3 and env_ns["obs"].shape == env_ns["env"].observation_space.shape
    assert set(env_ns["info"]["reward_parts"]) == {"works", "delay", "comfort", "safety"}
    agents_ns = next(ns for ns in spaces if "diff" in ns)
    assert agents_ns["summary"]["ci_low"] <= agents_ns["summary"]["mean_cost"] <= agents_ns["summary"]["ci_high"]
