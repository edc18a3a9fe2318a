"""Shared fixtures: the default synthetic campaign is simulated once per test session."""
import pytest


@pytest.fixture(scope="session")
def default_campaign():
    """The default Schweizer 2-32 campaign (16 maneuvers, seed 0) with simulation-rate histories."""
    from ebm.flighttest import simulate_campaign

    return simulate_campaign(seed=0, keep_history=True)


@pytest.fixture(scope="session")
def default_run(default_campaign):
    """ebm.pipeline.run on the default campaign's logs with the paper-like stall held out."""
    from ebm.pipeline import run

    return run([m.log for m in default_campaign.maneuvers], default_campaign.aircraft, holdout=["05-stall-1"])
