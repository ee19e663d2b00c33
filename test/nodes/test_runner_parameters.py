"""Which parameters a command line gives a node, read as rcl reads them (no private rclpy state)."""
from __future__ import annotations

import pytest

from contwrench_ros.nodes.runner import given_parameters


def test_params_file_keys_match_like_rcl(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    a: 1.0\n"
                    "/arm/*:\n  ros__parameters:\n    b: 2\n"
                    "tip_estimator:\n  ros__parameters:\n    c: x\n    nested:\n      d: true\n"
                    "/other/node:\n  ros__parameters:\n    e: 0\n")
    argv = ["exe", "--ros-args", "--params-file", str(path)]
    assert given_parameters(argv, "/tip_estimator") == ["a", "c", "nested.d"]
    assert given_parameters(argv, "/arm/tip_estimator") == ["a", "b"]
    assert given_parameters(argv, "/other/node") == ["a", "e"]
    assert given_parameters(argv, "/x/y/z") == ["a"]


def test_dash_p_and_sections(tmp_path):
    argv = ["exe", "-p", "outside:=1", "--ros-args", "-p", "rate:=5.0", "--param", "typo:=[1, 2]",
            "-r", "__node:=n", "--", "--ros-args", "-p", "late:=true"]
    assert given_parameters(argv, "/n") == ["late", "rate", "typo"]
    assert given_parameters(["exe"], "/n") == []


def test_missing_params_file_is_an_error(tmp_path):
    with pytest.raises(OSError):
        given_parameters(["exe", "--ros-args", "--params-file", str(tmp_path / "none.yaml")], "/n")
