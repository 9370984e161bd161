"""Run a Python snippet under the seccomp filter systemd's ``MemoryDenyWriteExecute=yes`` installs.

systemd (src/shared/seccomp-util.c, ``seccomp_memory_deny_write_execute``)
refuses, with EPERM: ``mmap`` asking for PROT_WRITE and PROT_EXEC together,
``mprotect`` / ``pkey_mprotect`` adding PROT_EXEC, ``shmat`` with SHM_EXEC.
This is the same filter in classic BPF, installed with prctl, so the test
needs neither systemd nor root: ``python tests/cell/mdwe.py -c 'code'`` or
``python tests/cell/mdwe.py -m edge run --config cell.toml``.
"""

from __future__ import annotations

import ctypes
import platform
import struct
import sys

# (audit arch, mmap, mprotect, pkey_mprotect, shmat)
ARCHES = {"x86_64": (0xC000003E, 9, 10, 329, 30), "aarch64": (0xC00000B7, 222, 226, 288, 196)}
LD_ABS, JEQ, AND, RET = 0x20, 0x15, 0x54, 0x06
ALLOW, EPERM = 0x7FFF0000, 0x00050000 | 1
PROT_WRITE, PROT_EXEC, SHM_EXEC = 0x2, 0x4, 0o100000
ARG2, NR, ARCH = 16 + 2 * 8, 0, 4


def _filter(arch: str) -> list[tuple[int, int, int, int]]:
    """(code, jump if true, jump if false, k); jumps count the instructions skipped."""
    audit, mmap_nr, mprotect_nr, pkey_nr, shmat_nr = ARCHES[arch]
    return [
        (LD_ABS, 0, 0, ARCH),                                  # 0
        (JEQ, 1, 0, audit),                                    # 1
        (RET, 0, 0, ALLOW),                                    # 2 another arch: not ours to judge
        (LD_ABS, 0, 0, NR),                                    # 3
        (JEQ, 3, 0, mmap_nr),                                  # 4 -> 8
        (JEQ, 5, 0, mprotect_nr),                              # 5 -> 11
        (JEQ, 4, 0, pkey_nr),                                  # 6 -> 11
        (JEQ, 6, 9, shmat_nr),                                 # 7 -> 14, else 17
        (LD_ABS, 0, 0, ARG2),                                  # 8 mmap: write and exec together
        (AND, 0, 0, PROT_WRITE | PROT_EXEC),                   # 9
        (JEQ, 7, 6, PROT_WRITE | PROT_EXEC),                   # 10 -> 18, else 17
        (LD_ABS, 0, 0, ARG2),                                  # 11 mprotect: any exec
        (AND, 0, 0, PROT_EXEC),                                # 12
        (JEQ, 4, 3, PROT_EXEC),                                # 13 -> 18, else 17
        (LD_ABS, 0, 0, ARG2),                                  # 14 shmat: SHM_EXEC
        (AND, 0, 0, SHM_EXEC),                                 # 15
        (JEQ, 1, 0, SHM_EXEC),                                 # 16 -> 18, else 17
        (RET, 0, 0, ALLOW),                                    # 17
        (RET, 0, 0, EPERM),                                    # 18
    ]


def install() -> None:
    prog = _filter(platform.machine())
    buf = ctypes.create_string_buffer(b"".join(struct.pack("HBBI", *ins) for ins in prog))
    fbuf = ctypes.create_string_buffer(struct.pack("HxxxxxxP", len(prog), ctypes.addressof(buf)))
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    if libc.prctl(38, 1, 0, 0, 0) != 0:  # PR_SET_NO_NEW_PRIVS
        raise OSError(ctypes.get_errno(), "PR_SET_NO_NEW_PRIVS")
    if libc.prctl(22, 2, ctypes.addressof(fbuf), 0, 0) != 0:  # PR_SET_SECCOMP, SECCOMP_MODE_FILTER
        raise OSError(ctypes.get_errno(), "PR_SET_SECCOMP")
    install.buffers = (buf, fbuf)


if __name__ == "__main__":
    install()
    if sys.argv[1] == "-m":
        import runpy
        sys.argv = [sys.argv[2], *sys.argv[3:]]
        runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
    else:
        exec(compile(sys.argv[2], "<mdwe>", "exec"))
