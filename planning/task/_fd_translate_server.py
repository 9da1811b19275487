"""A resident Fast Downward host: ``python planning/task/_fd_translate_server.py BIN_DIR PARENT_PID [WORKDIR]``.

Started once per process by :mod:`planning.task.fd_resident` and then fed
requests on stdin, one JSON object per line. Two kinds::

    {"args": [DOMAIN, PROBLEM, "--sas-file", SAS, ...], "log": LOG_PATH, "cwd": DIR}
    {"exec": [SEARCH_BIN, OPTION, ...], "stdin": SAS, "log": LOG_PATH, "cwd": DIR}

It imports Fast Downward's translator (the ``fast_downward`` package found in
``BIN_DIR``) once, then forks one child per request. A translate child runs
exactly what ``python -m fast_downward.translate ARGS`` runs; an exec child
runs the program (the search binary) with ``stdin`` as its input. Either has
stdout and stderr sent to ``LOG_PATH`` and exits with the program's exit code.
Every translation therefore starts from the same freshly imported, untouched
translator state, and a child that overruns its time can be killed without
harming the server.

Replies, one JSON line each: ``{"pid": N}`` when the child starts, then
``{"pid": N, "returncode": RC}`` when it ends (a negative RC is the signal
that ended it, as in :mod:`subprocess`). ``{"quit": true}`` ends the server.

Lifetime: nothing started here outlives the process that started the server
(``PARENT_PID``). The server watches that process (a pidfd on Linux, else a
poll of its parent pid) and, when it dies, kills the running child, removes
``WORKDIR`` (where the parent keeps the calls' files) and exits. End of
input without ``quit`` means the parent is dying (its pipes close before the
kernel reports its exit): the server waits up to a few seconds for that
report, then does the same. Each child gets ``PR_SET_PDEATHSIG = SIGKILL`` on Linux, so it
dies with the server even if the server is killed first. The server stays in
its parent's process group, so a kill of that group reaches all of them at
once. It ignores SIGINT (a terminal's Ctrl-C is its parent's to handle); its
children do not.

This file imports nothing from the project: it runs in its own interpreter.
"""

from __future__ import annotations

import ctypes
import json
import os
import select
import shutil
import signal
import sys
import time
import traceback

# Fast Downward's translator exit codes (driver/returncodes.py)
TRANSLATE_OUT_OF_MEMORY = 20
TRANSLATE_OUT_OF_TIME = 21
TRANSLATE_CRITICAL_ERROR = 30
TRANSLATE_INPUT_ERROR = 31
EXEC_FAILED = 127  # as a shell reports a program it could not run

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_POLL_S = 0.2  # parent check interval where there is no pidfd
# A dying parent closes its pipes before the kernel reports its exit: how long
# end of input waits for that report
_DYING_S = 5.0


def _run_translator(args: list[str]) -> int:
    """The body of ``fast_downward/translate/__main__.py`` as a function returning its exit code."""
    from fast_downward.translate import options, pddl_parser
    from fast_downward.translate.main import main

    def on_sigxcpu(signum, frame):
        print()
        print("Translator hit the time limit")
        sys.stdout.flush()
        os._exit(TRANSLATE_OUT_OF_TIME)

    signal.signal(signal.SIGXCPU, on_sigxcpu)
    try:
        options.set_options(args)
    except SystemExit as e:  # argparse rejected the options (it printed why)
        return int(e.code) if isinstance(e.code, int) else TRANSLATE_INPUT_ERROR
    emergency_memory = b"x" * 10**7  # as FD does: room to report a MemoryError
    try:
        main()
    except MemoryError:
        del emergency_memory
        print()
        print("Translator ran out of memory, traceback:")
        traceback.print_exc(file=sys.stdout)
        return TRANSLATE_OUT_OF_MEMORY
    except pddl_parser.ParseError as e:
        print(e)
        return TRANSLATE_INPUT_ERROR
    except SystemExit as e:
        return int(e.code) if isinstance(e.code, int) else TRANSLATE_CRITICAL_ERROR
    except BaseException:
        traceback.print_exc(file=sys.stdout)
        return TRANSLATE_CRITICAL_ERROR
    return 0


def _die_with_server(server_pid: int) -> None:
    """In a fresh child: be SIGKILLed when the server dies (Linux), or exit if it already has."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != server_pid:  # it died between fork and prctl
        os._exit(TRANSLATE_CRITICAL_ERROR)


def _redirect(stdin_path: str, log_path: str) -> None:
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    fd = os.open(stdin_path, os.O_RDONLY)  # never the server's requests
    os.dup2(fd, 0)
    os.close(fd)


def _child(request: dict, server_pid: int) -> None:
    """Run one request in the forked child and exit with its code (never returns)."""
    code = TRANSLATE_CRITICAL_ERROR
    try:
        _die_with_server(server_pid)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        _redirect(request.get("stdin") or os.devnull, request["log"])
        os.chdir(request.get("cwd") or ".")
        if "exec" in request:
            argv = [str(a) for a in request["exec"]]
            try:
                os.execv(argv[0], argv)
            except OSError as e:
                print(f"cannot run {argv[0]!r}: {e}")
                code = EXEC_FAILED
        else:
            code = _run_translator(list(request["args"]))
    except BaseException:
        traceback.print_exc(file=sys.stdout)
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _reply(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


class _Parent:
    """The process that started the server: is it still alive?"""

    def __init__(self, pid: int):
        self.pid = pid
        self.fd: int | None = None
        try:
            self.fd = os.pidfd_open(pid)  # readable once the whole process has exited
        except (AttributeError, OSError):  # not Linux >= 5.3: poll getppid instead
            pass

    def gone(self) -> bool:
        if os.getppid() != self.pid:  # reparented: the parent process has exited
            return True
        return self.fd is not None and bool(select.select([self.fd], [], [], 0)[0])

    def wait(self, fds: list[int], poll: bool = False) -> list[int]:
        """Wait until one of ``fds`` is readable or the parent dies (or a poll tick passes)."""
        watch = fds + ([self.fd] if self.fd is not None else [])
        timeout = _POLL_S if poll or self.fd is None else None
        return select.select(watch, [], [], timeout)[0]


def _wait_child(pid: int, parent: _Parent) -> int | None:
    """The child's return code, or None after killing it because the parent died."""
    try:
        child_fd = os.pidfd_open(pid)  # readable once it has exited
    except (AttributeError, OSError):
        child_fd = None
    try:
        while True:
            parent.wait([child_fd] if child_fd is not None else [], poll=child_fd is None)
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
            if parent.gone():
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return None
    finally:
        if child_fd is not None:
            os.close(child_fd)


def _bad_request(request) -> str | None:
    if not isinstance(request, dict) or "log" not in request:
        return "needs 'log' and 'args' or 'exec'"
    if "exec" in request:
        if not isinstance(request["exec"], list) or not request["exec"]:
            return "'exec' must be a non-empty list"
    elif not isinstance(request.get("args"), list):
        return "needs 'args' (a list) or 'exec'"
    return None


def serve(bin_dir: str, parent_pid: int, workdir: str | None = None) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = _Parent(parent_pid)
    if parent.gone():  # it died while this interpreter started
        return _shutdown(workdir, parent)
    sys.path.insert(0, bin_dir)
    # import the translator and everything its main() imports lazily, once
    import fast_downward.translate.main  # noqa: F401

    _reply({"ready": True, "pid": os.getpid()})
    server_pid = os.getpid()
    buf = b""
    while True:
        if b"\n" not in buf:
            if parent.gone():
                return _shutdown(workdir, parent)
            if 0 not in parent.wait([0]):
                continue
            chunk = os.read(0, 65536)
            if not chunk:  # end of input without "quit": the parent is dying
                return _shutdown(workdir, parent, wait_s=_DYING_S)
            buf += chunk
            continue
        raw, _, buf = buf.partition(b"\n")
        line = raw.decode("utf-8", errors="replace").strip()
        if not line:
            continue
        try:
            request = json.loads(line)
        except ValueError as e:
            _reply({"error": f"bad request: {e!r}"})
            continue
        if isinstance(request, dict) and request.get("quit"):  # the parent lives on
            return 0
        problem = _bad_request(request)
        if problem is not None:
            _reply({"error": f"bad request ({problem}): {line[:200]}"})
            continue
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(request, server_pid)
        _reply({"pid": pid})
        rc = _wait_child(pid, parent)
        if rc is None:
            return _shutdown(workdir, parent)
        _reply({"pid": pid, "returncode": rc})


def _shutdown(workdir: str | None, parent: _Parent, wait_s: float = 0.0) -> int:
    """Exit; if the parent is dead (or dies within ``wait_s``), remove its work directory."""
    deadline = time.monotonic() + wait_s
    while not parent.gone() and time.monotonic() < deadline:
        parent.wait([], poll=True)
    if workdir and parent.gone():
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    if len(sys.argv) not in (3, 4) or not sys.argv[2].isdigit():
        sys.exit(
            "usage: _fd_translate_server.py BIN_DIR PARENT_PID [WORKDIR]\n"
            "  BIN_DIR: the directory holding fast_downward/; PARENT_PID: the process whose "
            "death ends the server; WORKDIR: removed when that process dies"
        )
    sys.exit(serve(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) == 4 else None))
