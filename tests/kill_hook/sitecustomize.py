"""Test hook, imported at start-up by every Python process that has tests/kill_hook on its
PYTHONPATH (`interrupt_helpers.run_killed`): with REGRIND_TEST_KILL="<SIGNAL> <name>" (e.g.
"SIGKILL reference.npz"), the process sends the signal to its process group just before its first
rename (os.replace, os.rename) of something into a file or folder called <name> (a glob pattern),
or just after it with "<SIGNAL> <name> after", like a Ctrl-C on a terminal (SIGINT: to make and the
stage it runs) or a kill of the whole job, at the most delicate moments of a write. Without the
variable it does nothing."""

import os

_SPEC = os.environ.get("REGRIND_TEST_KILL")

if _SPEC:
    import fnmatch
    import signal
    import time

    _SIG, _NAME, *_WHEN = _SPEC.split()
    _fired = []

    def _signal():
        os.killpg(os.getpgrp(), getattr(signal, _SIG))
        time.sleep(10)  # the handler runs here (SIGINT: KeyboardInterrupt)

    def _killing(rename):
        def wrapper(src, dst, *args, **kwargs):
            if _fired or not fnmatch.fnmatchcase(os.path.basename(os.fspath(dst)), _NAME):
                return rename(src, dst, *args, **kwargs)
            _fired.append(True)
            if _WHEN == ["after"]:
                rename(src, dst, *args, **kwargs)
                return _signal()
            _signal()
            return rename(src, dst, *args, **kwargs)

        return wrapper

    os.replace = _killing(os.replace)
    os.rename = _killing(os.rename)
