"""The CPU description every benchmark table and the model comparison print."""

from __future__ import annotations

import os

import pytest

from mlnav.hardware import cpu_flags, cpu_model, describe_cpu, vector_isa

AMD = "processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 sse4_2 avx avx2 fma\n\n"
INTEL = (
    "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz\n"
    "flags\t\t: fpu avx2 avx512f avx512_bf16 amx_bf16 amx_tile\n\n"
    "processor\t: 1\nmodel name\t: another name\nflags\t\t: fpu\n"
)
ARM = "processor\t: 0\nBogoMIPS\t: 243.75\nFeatures\t: fp asimd evtstrm aes crc32\n\n"


@pytest.mark.parametrize(
    ("text", "flags", "isa", "model"),
    [
        (AMD, {"fpu", "sse2", "sse4_2", "avx", "avx2", "fma"}, "AVX2", "AMD EPYC"),
        (
            INTEL,
            {"fpu", "avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile"},
            "AVX-512 + AMX-BF16",
            "Intel(R) Xeon(R) Platinum 8481C CPU @ 2.70GHz",
        ),
        (ARM, {"fp", "asimd", "evtstrm", "aes", "crc32"}, "NEON", None),
    ],
)
def test_cpuinfo_is_read_from_the_first_processor_block(tmp_path, text, flags, isa, model):
    info = tmp_path / "cpuinfo"
    info.write_text(text)
    assert cpu_flags(info) == flags
    assert vector_isa(cpu_flags(info)) == isa
    if model is not None:  # aarch64's cpuinfo has no model name: the platform's stands in
        assert cpu_model(info) == model
        assert describe_cpu(info) == f"{model}, {isa}, {os.cpu_count()} cpus"
    else:
        assert cpu_model(info)  # never empty
        assert describe_cpu(info).endswith(f", {isa}, {os.cpu_count()} cpus")


def test_a_missing_cpuinfo_gives_no_flags_and_no_isa(tmp_path):
    missing = tmp_path / "missing"
    assert cpu_flags(missing) is None
    assert vector_isa(None) is None
    assert vector_isa({"fpu", "mmx"}) is None
    assert cpu_model(missing)  # the platform module's name
    assert describe_cpu(missing).endswith(f"{os.cpu_count()} cpus")
    assert vector_isa({"avx512f", "avx512_bf16", "avx2"}) == "AVX-512 BF16"
    assert vector_isa({"avx2", "avx_vnni"}) == "AVX2 + VNNI"
