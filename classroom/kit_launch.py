"""The grader's launcher: it starts one graded test's pytest and waits for it, so that the code under
test is never a child of the grader itself.

`assign.py grade` starts this file from a private folder, in a session of its own, as

    python kit_launch.py MEMORY_BYTES [--read-only DIR ...] [--hide PATH ...] -- COMMAND ...

and, where Linux lets it (`unshare`, from util-linux: as root, or in a user namespace), inside new
PID, mount and network namespaces, of which this process is the first (PID 1). There it:
- makes each --read-only folder (the test's fresh copy of the project, the plugin) read-only for
  everyone, root included, by a read-only bind mount: a test cannot rewrite the tests or the
  conftest that later tests and the training run use;
- hides each --hide path (the grader's checkout, with the reference bodies and its history; the
  folder the copy was uploaded to) under an empty tmpfs, or /dev/null for a file;
- sees no other process: `os.getppid()` is 0, the grader is not there to be signalled, and its
  /proc (command line, working folder) cannot be read;
- has no network but loopback.
Everywhere it caps the address space of what it starts (`resource.setrlimit(RLIMIT_AS)`: an answer
that allocates without bound gets a MemoryError instead of the machine), ignores the signals an
answer could send its parent, and exits with the test's exit status. When this process ends, the
kernel ends every process left in its PID namespace, and the grader kills its process group: a
child that an answer forks does not outlive its test."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

SIGNALS = ("SIGTERM", "SIGINT", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2")


def mount(*args: str) -> None:
    done = subprocess.run(["mount", *args], capture_output=True, text=True)
    if done.returncode != 0:
        print(f"kit_launch: mount {' '.join(args)}: {done.stderr.strip()}", file=sys.stderr)
        sys.exit(3)


def main() -> None:
    memory_bytes, rest = int(sys.argv[1]), sys.argv[2:]
    split = rest.index("--")
    options, command = rest[:split], rest[split + 1 :]
    read_only = [options[k + 1] for k in range(0, len(options), 2) if options[k] == "--read-only"]
    hidden = [options[k + 1] for k in range(0, len(options), 2) if options[k] == "--hide"]
    if os.getpid() == 1:  # inside the namespaces unshare made: the mounts are this test's own
        for path in read_only:
            mount("--bind", path, path)
            mount("-o", "remount,bind,ro", path)
        for path in hidden:
            if os.path.isdir(path):
                mount("-t", "tmpfs", "-o", "ro,size=4k", "kit-hidden", path)
            elif os.path.exists(path):
                mount("--bind", "/dev/null", path)
    for name in SIGNALS:
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    if memory_bytes > 0:
        try:
            resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
        except (ValueError, OSError) as error:  # macOS may refuse to lower RLIMIT_AS: the test runs uncapped
            print(f"kit_launch: no memory cap here ({error})", file=sys.stderr)

    def default_signals() -> None:  # the test itself may be interrupted as usual
        for name in SIGNALS:
            signal.signal(getattr(signal, name), signal.SIG_DFL)

    # the verdict's pipe (kit_verdict.py reads it) is handed on; every other descriptor is closed
    verdict_fd = int(os.environ.get("KIT_VERDICT_FD", "-1"))  # -1: the grader's probe of the sandbox
    sys.exit(subprocess.call(command, preexec_fn=default_signals, pass_fds=(verdict_fd,) if verdict_fd >= 0 else ()))


if __name__ == "__main__":
    main()
