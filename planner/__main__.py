import os
import sys

from .cli import main, process_started

code = main(started=process_started())
# the answer is out: leave without tearing down the interpreter's objects one by one (the map's
# distance field, GVD and LRCG of a 256 x 256 map took 0.7-1.2 s of it), which ``--time-limit``
# would otherwise not cover
try:
    sys.stdout.flush()
    sys.stderr.flush()
except (BrokenPipeError, ValueError):
    code = 141 if code == 0 else code
os._exit(code)
