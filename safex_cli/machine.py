"""What machine this is, for the figures benches and reports print beside their timings."""

from __future__ import annotations

import os
import platform
from pathlib import Path

# the widest matrix instructions the CPU has: what makes one 2-core machine twice another's speed
_ISA = (("amx_tile", "AMX"), ("avx512f", "AVX-512"), ("avx2", "AVX2"))


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (empty where there is none)."""
    info: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            info.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return info


def numeric_flags() -> list[str]:
    """The matrix instructions the CPU has that change numerics, widest first (AMX, AVX-512,
    AVX2): kernels that use them sum in another order."""
    flags = set(_cpuinfo().get("flags", "").split())
    return [label for flag, label in _ISA if flag in flags]


def cpu_model() -> str:
    """The CPU's model name, its widest matrix instructions and the cores this process may use,
    e.g. 'AMD EPYC 7B13 (AVX2), 2 cores'."""
    info = _cpuinfo()
    name = info.get("model name") or platform.processor() or platform.machine()
    isa = next(iter(numeric_flags()), "")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{name}{f' ({isa})' if isa else ''}, {cores} cores"


def cpu_identity() -> dict[str, str]:
    """What tells two CPU models apart where their names agree ('AMD EPYC' names several): the
    vendor, family, model, stepping and microcode of /proc/cpuinfo, 'unknown' where it gives
    none."""
    info = _cpuinfo()
    fields = {
        "vendor": "vendor_id",
        "family": "cpu family",
        "model": "model",
        "stepping": "stepping",
        "microcode": "microcode",
    }
    return {name: info.get(key) or "unknown" for name, key in fields.items()}


def cpu_id_text(ident: dict[str, str]) -> str:
    """A ``cpu_identity`` on one line: 'AuthenticAMD family 25 model 1 stepping 1 microcode
    0x1000065'."""
    keys = ("family", "model", "stepping", "microcode")
    fields = [f"{k} {ident.get(k, 'unknown')}" for k in keys]
    return " ".join([ident.get("vendor", "unknown"), *fields])


def machine_id() -> str:
    """This boot's identifier (/proc/sys/kernel/random/boot_id): it differs between two machines
    of one CPU model, and a reboot counts as another machine (what a machine kept, a reboot may
    not); 'unknown' where the system gives none. Not /etc/machine-id: a disk image copies it."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip() or "unknown"
    except OSError:
        return "unknown"
