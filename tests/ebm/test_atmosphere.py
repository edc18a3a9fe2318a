"""ISA against tabulated values (ICAO Standard Atmosphere, ISO 2533)."""
import numpy as np
import pytest

from ebm.atmosphere import density, isa

# altitude [m], temperature [K], pressure [Pa], density [kg/m^3] from the ICAO standard atmosphere table
TABLE = [
    (0.0, 288.15, 101325.0, 1.2250),
    (1000.0, 281.65, 89874.6, 1.1116),
    (3000.0, 268.65, 70108.5, 0.9091),
    (5000.0, 255.65, 54019.9, 0.7361),
    (11000.0, 216.65, 22632.1, 0.3639),
    (15000.0, 216.65, 12044.6, 0.1937),
]


@pytest.mark.parametrize("h,T,p,rho", TABLE)
def test_isa_matches_the_table(h, T, p, rho):
    """Temperature, pressure and density within 0.05 % of the ICAO table."""
    T_, p_, rho_ = isa(h)
    assert T_ == pytest.approx(T, rel=5e-4)
    assert p_ == pytest.approx(p, rel=5e-4)
    assert rho_ == pytest.approx(rho, rel=5e-4)


def test_density_is_vectorised_and_refuses_out_of_range():
    """Arrays go through elementwise; an altitude outside -2..20 km is an error naming it."""
    h = np.array([0.0, 1000.0, 3000.0])
    assert np.allclose(density(h), [r for _, _, _, r in TABLE[:1] + TABLE[1:3]], rtol=5e-4)
    with pytest.raises(ValueError, match="25000"):
        density(25000.0)
    with pytest.raises(ValueError, match="nan"):
        density(np.nan)
