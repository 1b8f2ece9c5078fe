"""Runs the test binaries `cargo test --no-run --message-format=json` built, two at a time.

    python3 tests/lib/run_tests.py ARTIFACTS.json ALONE,... [JOBS]

Half the suite's time is spent waiting (on sockets, a camera paced at 30 frames per second,
child processes, a controller's settle), so one of the two cores idles while cargo runs the
binaries one after the other; here they run JOBS at a time (2 by default), as cargo would run
each (its package's directory as the working directory, CARGO_MANIFEST_DIR and CARGO_PKG_NAME
set). The binaries named in ALONE (test targets whose assertions compare timings, such as a
loop rate with and without clients) run afterwards, one at a time, with nothing else running.
Each binary's output is printed whole when it ends; the exit status is non-zero when any binary
failed, and the failures are listed last.
"""

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor


def binaries(artifacts_path):
    """(name, kind, executable, package directory, package name) of every test binary."""
    out = []
    with open(artifacts_path) as f:
        for line in f:
            try:
                msg = json.loads(line)
            except json.JSONDecodeError:
                continue
            if msg.get("reason") != "compiler-artifact" or not msg.get("executable"):
                continue
            if not msg.get("profile", {}).get("test"):
                continue
            target = msg["target"]
            manifest_dir = os.path.dirname(msg["manifest_path"])
            package = msg["package_id"]
            # "path+file:///work/main/server/core#photoservo-core@0.1.0" and older forms.
            name = package.split("#")[-1].split("@")[0] if "#" in package else package.split()[0]
            out.append((target["name"], target["kind"][0], msg["executable"], manifest_dir, name))
    return out


def run(entry):
    name, kind, exe, cwd, package = entry
    env = dict(os.environ, CARGO_MANIFEST_DIR=cwd, CARGO_PKG_NAME=package)
    started = time.monotonic()
    p = subprocess.run([exe], cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    return entry, p.returncode, p.stdout.decode(errors="replace"), time.monotonic() - started


def report(result, failed):
    (name, kind, exe, cwd, package), rc, output, seconds = result
    print(f"     Running {package} {kind} {name} ({os.path.relpath(exe)}) in {seconds:.1f} s", flush=True)
    sys.stdout.write(output)
    sys.stdout.flush()
    if rc != 0:
        failed.append(f"{package} {kind} {name} (exit {rc})")


def main():
    artifacts, alone_list = sys.argv[1], sys.argv[2]
    jobs = int(sys.argv[3]) if len(sys.argv) > 3 else 2
    alone = {a for a in alone_list.split(",") if a}
    every = binaries(artifacts)
    if not every:
        sys.exit(f"no test binary in {artifacts}")
    unknown = alone - {e[0] for e in every}
    if unknown:
        sys.exit(f"no test binary named {', '.join(sorted(unknown))} (ALONE)")
    together = [e for e in every if e[0] not in alone]
    by_itself = [e for e in every if e[0] in alone]
    failed = []
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        for result in pool.map(run, together):
            report(result, failed)
    for entry in by_itself:
        report(run(entry), failed)
    print(f"== {len(every)} test binaries, {len(together)} {jobs} at a time, {len(by_itself)} alone")
    if failed:
        print("== failed: " + "; ".join(failed))
        sys.exit(1)


if __name__ == "__main__":
    main()
