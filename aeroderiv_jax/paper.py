"""Values printed in the paper (DOI 10.2514/1.46053), for comparison only, never as results.

Only the values the project compares with are here; an entry that the printed tables have but
that we do not hold is simply absent (the comparison columns then say so). Keys follow
:mod:`aeroderiv_jax._keys`. RSTD in percent.
"""

from __future__ import annotations

__all__ = ["TABLE2_EEM", "TABLE2_PDM", "TABLE2_DELTA", "PDM_RSTD_BY_OUTPUT", "DOI"]

DOI = "10.2514/1.46053"


def _t(rows):
    return {k: {"avg": a, "rstd_pct": r} for k, (a, r) in rows.items()}


#: Table 2, equation-error column (estimate, RSTD %).
TABLE2_EEM = _t({
    "CY_0": (-0.0071, 0.70), "CY_beta": (-1.0483, 0.20), "CY_p": (0.2058, 2.81),
    "CY_r": (0.6157, 2.57), "CY_da": (0.0083, 12.93), "CY_dr": (0.1909, 1.79),
    "Cl_0": (-0.0002, 7.18), "Cl_beta": (-0.1127, 0.74), "Cl_p": (-0.7557, 0.30),
    "Cl_r": (0.2866, 2.18), "Cl_da": (-0.1928, 0.22), "Cl_dr": (0.0439, 3.06),
    "Cn_0": (0.0029, 0.71), "Cn_beta": (0.2572, 0.34), "Cn_p": (-0.0921, 2.57),
    "Cn_r": (-0.1265, 5.13), "Cn_da": (-0.0119, 3.74), "Cn_dr": (-0.1430, 0.98),
})

#: The RSTD the PDM column prints for every derivative of one output.
PDM_RSTD_BY_OUTPUT = {"CY": 1.68, "Cl": 0.49, "Cn": 2.39}

#: Table 2, PDM column: the derivatives with |value| >= 0.04 (AVG, RSTD %).
TABLE2_PDM = _t({
    "CY_beta": (-1.0557, 1.68), "CY_p": (0.2027, 1.68), "CY_r": (0.6116, 1.68),
    "CY_dr": (0.1902, 1.68),
    "Cl_beta": (-0.1134, 0.49), "Cl_p": (-0.7584, 0.49), "Cl_r": (0.2809, 0.49),
    "Cl_da": (-0.1934, 0.49), "Cl_dr": (0.0442, 0.49),
    "Cn_beta": (0.2587, 2.39), "Cn_p": (-0.0912, 2.39), "Cn_r": (-0.1252, 2.39),
    "Cn_dr": (-0.1419, 2.39),
})
TABLE2_PDM["Cl_0"] = {"avg": -0.0002, "rstd_pct": None}

#: Table 2, delta column: only the constant we hold (its sign is noise: RSTD 211%).
TABLE2_DELTA = _t({"Cl_0": (0.0002, 211.0)})
