"""The committed gRPC stubs are what app/robot/robot.proto generates (regenerate with the command in
its header when this fails)."""
from __future__ import annotations

from pathlib import Path

from grpc_tools import protoc  # the test extra

ROOT = Path(__file__).resolve().parents[1]
STUBS = ("robot_pb2.py", "robot_pb2.pyi", "robot_pb2_grpc.py")


def test_the_committed_stubs_match_the_proto(tmp_path):
    status = protoc.main(["grpc_tools.protoc", f"-I{ROOT}", f"--python_out={tmp_path}", f"--pyi_out={tmp_path}",
                          f"--grpc_python_out={tmp_path}", str(ROOT / "app/robot/robot.proto")])
    assert status == 0
    stale = [name for name in STUBS
             if (tmp_path / "app/robot" / name).read_text() != (ROOT / "app/robot" / name).read_text()]
    assert stale == [], f"regenerate {', '.join(stale)} (the command is in app/robot/robot.proto's header)"
