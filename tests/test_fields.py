"""taichi_diaphragm.fields: on Vulkan in f64, a 4-byte field of odd length no longer
shifts the f64 field after it onto its own last element (taichi-dev/taichi#8803)."""
import subprocess
import sys

_SCRIPT = """
import sys
import taichi as ti
ti.init(arch=ti.vulkan, default_fp=ti.f64, log_level=ti.ERROR)
from taichi_diaphragm.fields import field
make = {"raw": lambda dtype, shape: ti.field(dtype, shape=shape),
        "padded": field}[sys.argv[1]]
flag = make(ti.i32, ())          # 4 B: the next field would start at 4 mod 8
ints = make(ti.i32, 1000)        # 4,000 B
doubles = make(float, 1000)      # f64


@ti.kernel
def write():
    for i in doubles:
        doubles[i] = 1.0


ints.fill(7)
flag[None] = 5
write()
print(ints.to_numpy()[-1], flag[None], doubles.to_numpy().min())
"""


def _run(script, kind: str) -> list[float]:
    r = subprocess.run([sys.executable, str(script), kind], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return [float(v) for v in r.stdout.split()[-3:]]


def test_padded_fields_keep_f64_fields_off_their_neighbours_on_vulkan(tmp_path):
    script = tmp_path / "layout.py"  # a file: Taichi reads a kernel's source from it
    script.write_text(_SCRIPT)
    raw_last, _, raw_doubles = _run(script, "raw")
    # the upstream bug, shown so that this test cannot pass for want of it: writing
    # the doubles clears the last int (the low half of 1.0). If it stops, Taichi has
    # fixed #8803, and fields.py can go.
    assert raw_doubles == 1.0 and raw_last == 0.0, "taichi-dev/taichi#8803 looks fixed"
    last, flag, doubles = _run(script, "padded")
    assert (last, flag, doubles) == (7.0, 5.0, 1.0)
