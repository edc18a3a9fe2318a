"""The ATTAS benchmark (benchmarks/attas_accuracy.py): the conversion of the book's estimates, and the
acceptance of issue 19 on the recordings themselves.

The conversion is checked by running it backwards with the book's forward definitions (primed lateral
derivatives, nose-boom angles, dimensional derivatives), which it inverts; that needs no data.  The
acceptance runs the example's command on the book's recordings, found through ``$EBM_ATTAS_DATA`` or in
``data/attas/flt_data`` of this repository (git-ignored: the data are (c) AIAA / the author); without
them those tests are skipped, saying so.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import attas_accuracy as A  # noqa: E402

from ebm.io import aircraft_files_for, load_aircraft  # noqa: E402
from ebm.pipeline import run  # noqa: E402

DATA = A.data_folder()


def _needs_data():
    if DATA is None or any(not (DATA / s).is_file() for s in A.SOURCES):
        pytest.skip(f"the DLR ATTAS recordings of Jategaonkar's book ({', '.join(A.SOURCES)}) are not here: set "
                    f"EBM_ATTAS_DATA to the book's flt_data folder or put it at {A.DEFAULT_DATA} (git-ignored)")


def test_the_conversion_inverts_the_books_definitions():
    """Forward from the converted derivatives with the book's own definitions, at an arbitrary flight
    condition: dimensional M = Cm qbar S c / Iyy (rates times c / 2V), the nose boom's alpha_boom = alpha
    - q x / V (so M_q,book = M_q + M_alpha x / V) and beta_boom = beta + r x / V, primed L' = (L + Ixz/Ixx
    N) / (1 - Ixz^2 / (Ixx Izz)) and N' likewise, Cl and Cn about the full span: the book's numbers come
    back to 1e-10."""
    ac = load_aircraft(A.EXAMPLE / "attas.json")
    book = A.book_parameters(None)
    lon, lat = {"V": 128.0, "rho": 0.76}, {"V": 131.0, "rho": 0.75}
    c = A.book_nondimensional(ac, book, lon, lat)
    I, S, x = ac.inertia, ac.wing_area, A.BOOM_X
    qS = 0.5 * lon["rho"] * lon["V"] ** 2 * S
    Ma = c["Cm_alpha"] * qS * ac.chord / I.Iyy
    Mq = c["Cm_q+Cm_alphadot"] * qS * ac.chord / I.Iyy * ac.chord / (2 * lon["V"])
    assert Ma == pytest.approx(book["case11"][5], rel=1e-12)
    assert Mq + Ma * x / lon["V"] == pytest.approx(book["case11"][6], rel=1e-12)
    assert c["Cm_de"] * qS * ac.chord / I.Iyy == pytest.approx(book["case11"][7], rel=1e-12)
    V = lat["V"]
    qS = 0.5 * lat["rho"] * V ** 2 * S
    L = {"p": c["Cl_p"] * qS * ac.span / I.Ixx * ac.span / (2 * V), "da": c["Cl_da"] * qS * ac.span / I.Ixx,
         "beta": c["Cl_beta"] * qS * ac.span / I.Ixx}
    N = {"beta": c["Cn_beta"] * qS * ac.span / I.Izz, "dr": c["Cn_dr"] * qS * ac.span / I.Izz,
         "r": c["Cn_r"] * qS * ac.span / I.Izz * ac.span / (2 * V)}
    # the other halves of the pairs come from the converter's unprimed solution, checked by priming it again
    Lp, Lr, Lda, Ldr, Lb, _, Np, Nr, Nda, Ndr, Nb, _ = book["case03"]
    d = 1.0 - I.Ixz ** 2 / (I.Ixx * I.Izz)
    for key, (Lbook, Nbook) in {"p": (Lp, Np), "da": (Lda, Nda), "beta": (Lb, Nb)}.items():
        N_k = (Nbook * d - I.Ixz / I.Izz * L[key])  # N' d = N + Ixz/Izz L
        assert (L[key] + I.Ixz / I.Ixx * N_k) / d == pytest.approx(Lbook, rel=1e-10), key
    for key, (Lbook, Nbook) in {"beta": (Lb, Nb), "dr": (Ldr, Ndr)}.items():
        L_k = Lbook * d - I.Ixz / I.Ixx * N[key]
        assert (N[key] + I.Ixz / I.Izz * L_k) / d == pytest.approx(Nbook, rel=1e-10), key
    # yaw rate: the book's r derivatives hold the boom's r x / V share of beta's; primed again from the
    # converter's body-axis N_r and the book's (boom-corrected) L'_r
    Lr_body = (Lr + Lb * x / V) * d - I.Ixz / I.Ixx * N["r"]
    assert (N["r"] + I.Ixz / I.Izz * Lr_body) / d - Nb * x / V == pytest.approx(Nr, rel=1e-10)


def test_the_printed_book_values_are_the_books_files():
    """The values printed in the benchmark are parOEM of the book's chapter07 files, where they are here."""
    _needs_data()
    chapter = DATA.parent
    if not (chapter / "chapter07" / "mDefCase11.m").is_file():
        pytest.skip(f"{chapter / 'chapter07'} not here: the book's code beside flt_data")
    book = A.book_parameters(chapter)
    assert book["source"] == str(chapter / "chapter07")
    assert np.allclose(book["case11"], A.BOOK_CASE11, rtol=1e-5)
    assert np.allclose(book["case03"], A.BOOK_CASE03, rtol=1e-4)


@pytest.fixture(scope="module")
def attas(tmp_path_factory):
    _needs_data()
    logs = A.import_logs(DATA, tmp_path_factory.mktemp("attas"))
    return logs, load_aircraft(A.EXAMPLE / "attas.json")


def test_all_eight_maneuvers_are_estimated_and_none_refused(attas):
    """Issue 19: from the mapping and aircraft file of examples/attas, no sigma set by hand, the six
    linear-range maneuvers and both stalls are estimated; none is refused."""
    logs, aircraft = attas
    own, _ = aircraft_files_for(list(logs.values()), A.EXAMPLE / "attas.json")
    assert set(own) == set(A.STALLS)
    result = run([logs[n] for n in A.LINEAR + A.STALLS], aircraft, (), aircraft_for=own)
    status = A.status(result, A.LINEAR + A.STALLS)
    assert [s["maneuver"] for s in status if s["status"] == "refused"] == [], status


def test_the_linear_range_model_against_the_book_and_elv2(attas):
    """Issue 19: fitted on the linear-range maneuvers without Elv2 with the example's settings, at least 7
    of the 9 cruise derivatives within 25 % of the book's converted estimates (measured 7), and Elv2 flown
    with q Theil U below 0.3 (0.193) and a_z R^2 about its mean above 0.8 (0.818)."""
    logs, aircraft = attas
    truth = A.book_nondimensional(aircraft, A.book_parameters(DATA.parent if (DATA.parent / "chapter07").is_dir()
                                                              else None),
                                  A.flight_condition(logs, A.CASE11_MANEUVERS), A.flight_condition(logs, A.CASE03_MANEUVERS))
    case = A.linear_case(logs, aircraft, truth, A.RECOMMENDED, A._cached({}))
    assert case["hits"] >= 7, case["derivatives"]
    v = case["validation"]
    assert v["estimated"] and v["held_out"] and v["stopped_at_s"] is None
    assert v["q"]["theil"] < 0.3 and v["az"]["r2"] > 0.8, v
