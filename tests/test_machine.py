"""What results files record about the machine (lwmnav.machine)."""

from __future__ import annotations

from lwmnav.machine import cpu_model

BLOCK = """processor\t: {n}
vendor_id\t: AuthenticAMD
cpu family\t: 23
model\t\t: 1
model name\t: AMD EPYC
flags\t\t: fpu sse4_2 avx avx2 fma
"""


def test_the_cpu_names_its_family_model_and_vector_unit(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text(BLOCK.format(n=0) + "\n" + BLOCK.format(n=1).replace("model name\t: AMD EPYC", "model name\t: other"))
    assert cpu_model(info) == "AMD EPYC (family 23, model 1, avx2)"  # the first processor's block
    info.write_text(BLOCK.format(n=0).replace(" avx avx2 fma", " avx512f avx2"))
    assert cpu_model(info) == "AMD EPYC (family 23, model 1, avx512f)"


def test_without_cpuinfo_it_falls_back_to_the_platform(tmp_path):
    assert cpu_model(tmp_path / "missing") not in ("", "AMD EPYC (family 23, model 1, avx2)")
