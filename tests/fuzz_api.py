"""Fuzz the REST API from its own OpenAPI schema: schemathesis generates valid and invalid
requests for every operation and checks that none answers 500, and that every answer (status, content
type, headers, body) is what the schema says. Runs against a real `dbap serve` process on loopback with
its own temp database and an operator token, so the mutating routes are reached past auth too.

    .venv/bin/python -m tests.fuzz_api [--max-examples 25] [--seed 0]   (make fuzz; .ci/run bounds it)

Not a pytest module (no test_ prefix): it is its own make target, bounded by --max-examples."""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.api_support import ServerProcess

CHECKS = ("not_a_server_error,status_code_conformance,content_type_conformance,response_headers_conformance,"
          "response_schema_conformance,negative_data_rejection,missing_required_header,unsupported_method")
# The SSE stream never ends by design: fuzzing it would only time out. Its query and header are
# bounded like the others' (tests/test_hostile.py asks it the hostile questions).
EXCLUDE = ["--exclude-path", "/api/events"]
# How long the token and the server may take to come up: minutes, since a CI machine busy with other
# jobs can be slow to start a Python process; both are polled, so a quick machine does not wait.
STARTUP_S = 300


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--max-examples", type=int, default=25, help="test cases per API operation")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-time", type=int, default=110, help="seconds for the whole run")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="dbap-fuzz-") as tmp:
        server = ServerProcess(Path(tmp), Path(tmp) / "cache", env={"DBAP_TORCH_THREADS": "1"})
        headers = server.create_token("fuzzer", timeout_s=STARTUP_S)
        try:
            url = server.start(timeout_s=STARTUP_S)
            command = [str(Path(sys.executable).with_name("st")), "run", f"{url}/openapi.json", "--checks", CHECKS,
                       "--max-examples", str(args.max_examples), "--seed", str(args.seed), "--max-time",
                       str(args.max_time), "--request-timeout", "30", "--workers", "1", "--no-shrink",
                       "--phases", "examples,coverage,fuzzing", "-H",
                       f"Authorization: {headers['Authorization']}", *EXCLUDE]
            return subprocess.run(command, cwd=tmp, check=False).returncode  # its cache stays out of the repo
        finally:
            server.close()
            if "Traceback" in server.log():
                print(server.log()[-4000:], file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
