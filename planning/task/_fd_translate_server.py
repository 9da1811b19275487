"""A resident Fast Downward translator: ``python planning/task/_fd_translate_server.py BIN_DIR``.

Started once by :mod:`planning.task.fd_resident` and then fed requests on stdin,
one JSON object per line::

    {"args": [DOMAIN, PROBLEM, "--sas-file", SAS, ...], "log": LOG_PATH, "cwd": DIR}

It imports Fast Downward's translator (the ``fast_downward`` package found in
``BIN_DIR``) once, then forks one child per request. The child runs exactly
what ``python -m fast_downward.translate ARGS`` runs, with stdout and stderr
sent to ``LOG_PATH``, and exits with the translator's exit code. Every request
therefore starts from the same freshly imported, untouched translator state,
and a child that overruns its time can be killed without harming the server.

Replies, one JSON line each: ``{"pid": N}`` when the child starts, then
``{"pid": N, "returncode": RC}`` when it ends (a negative RC is the signal
that ended it, as in :mod:`subprocess`). The server exits at end of input,
so it never outlives the process that started it.

This file imports nothing from the project: it runs in its own interpreter.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import traceback

# Fast Downward's translator exit codes (driver/returncodes.py)
TRANSLATE_OUT_OF_MEMORY = 20
TRANSLATE_OUT_OF_TIME = 21
TRANSLATE_CRITICAL_ERROR = 30
TRANSLATE_INPUT_ERROR = 31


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


def _child(request: dict) -> None:
    """Run one request in the forked child and exit with the translator's code (never returns)."""
    code = TRANSLATE_CRITICAL_ERROR
    try:
        fd = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)  # the child never reads the server's requests
        os.close(devnull)
        os.chdir(request.get("cwd") or ".")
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


def serve(bin_dir: str) -> int:
    sys.path.insert(0, bin_dir)
    # import the translator and everything its main() imports lazily, once
    import fast_downward.translate.main  # noqa: F401

    _reply({"ready": True, "pid": os.getpid()})
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            request = json.loads(line)
        except ValueError as e:
            _reply({"error": f"bad request: {e!r}"})
            continue
        if not isinstance(request, dict) or not {"args", "log"} <= request.keys():
            _reply({"error": f"bad request (needs 'args' and 'log'): {line.strip()[:200]}"})
            continue
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            _child(request)
        _reply({"pid": pid})
        _, status = os.waitpid(pid, 0)
        rc = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
        _reply({"pid": pid, "returncode": rc})
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: _fd_translate_server.py BIN_DIR (the directory holding fast_downward/)")
    sys.exit(serve(sys.argv[1]))
