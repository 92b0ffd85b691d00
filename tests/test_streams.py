"""The one ``/dev/null`` helper: a closed descriptor is filled (not closed again), a silenced one
is restored with what Python had buffered flushed first."""

from __future__ import annotations

import os
import subprocess
import sys

SCRIPT = """
import os, sys
from twsbr_gym.streams import silence, silenced
silence(2)                                    # closed by the shell: the open itself fills fd 2
os.write(2, b"into /dev/null")
print(os.readlink("/proc/self/fd/2"), flush=True)
print("buffered before", end=" ")
with silenced(1):
    os.write(1, b"a C library's line\\n")
print("and after")
"""


def test_silence_fills_a_closed_descriptor_and_silenced_restores_it():
    out = subprocess.run(  # started with stderr closed, as ``2>&-`` starts it
        [sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, text=True, preexec_fn=lambda: os.close(2)
    )
    assert out.returncode == 0
    assert out.stdout.splitlines() == ["/dev/null", "buffered before and after"]
