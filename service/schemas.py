"""Request and response bodies (pydantic v2): ``XCreate`` what a client sends, ``XPublic`` what it gets."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ebm.regression import SELECTIONS, RegressionConfig

from .auth import TEAM_PATTERN

__all__ = ["CampaignCreate", "ModelOptions", "ModelCreate", "UploadAccepted", "ModelAccepted", "JobPublic"]

_RC = RegressionConfig()


class CampaignCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200, description="unique name of the campaign")
    aircraft_id: int = Field(description="id from POST /aircraft")
    team: str | None = Field(default=None, pattern=TEAM_PATTERN,
                             description="the owning team: only its tokens (and admin tokens of no team) see the "
                                         "campaign; default the token's team; null: every token")


class ModelOptions(BaseModel):
    """Stepwise-regression settings (ebm.regression's defaults)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    selection: Literal["nominal", "effective", "robust", "pse", "cv"] = Field(
        default=_RC.selection, description="the rule that admits a term into a subspace's fit: "
                                           + "; ".join(f"{k}: {v}" for k, v in SELECTIONS.items()))
    maneuver_offsets: bool = Field(
        default=_RC.maneuver_offsets, description="give every maneuver of a subspace an offset of its own, so that the "
                                                  "derivatives come from the variation within each maneuver (maneuvers "
                                                  "flown at different trims, configurations or thrust)")
    primary_uncorrected: bool = Field(
        default=_RC.primary_uncorrected, description="'effective' and 'robust' test each moment's damping and primary "
                                                     "control term (p_hat, da in Cl; q_hat, de in Cm; r_hat, dr in Cn) "
                                                     "on its own rather than against the best of many candidates")
    f_enter: float = Field(default=_RC.f_enter, gt=0, description="the 'nominal' rule's partial F a candidate needs to enter")
    f_remove: float = Field(default=_RC.f_remove, gt=0, description="the 'nominal' rule's partial F below which a term leaves")
    max_lack_of_fit: float = Field(default=_RC.max_lack_of_fit, gt=0,
                                   description="residual s / estimation sigma above which a fit is flagged")
    min_excitation: float = Field(default=_RC.min_excitation, ge=0,
                                  description="spread of alpha (beta) in a subspace over its estimation sigma below "
                                              "which its derivatives are not fitted there (0: no check)")

    @model_validator(mode="after")
    def _order(self) -> "ModelOptions":
        if not self.f_remove < self.f_enter:
            raise ValueError(f"f_remove ({self.f_remove:g}) must be below f_enter ({self.f_enter:g}), "
                             "else the stepwise search can cycle")
        return self


class ModelCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    holdout: list[str] = Field(default_factory=list, description="maneuver names to validate on but not model")
    options: ModelOptions = Field(default_factory=ModelOptions)
    diagnose: bool = Field(False, description="also diagnose missing physics (minutes more; the diagnosis and its "
                                              "figures go into the model's report)")


class UploadAccepted(BaseModel):
    maneuver_id: int
    job_id: int | None
    name: str
    sha256: str
    existing: bool = Field(description="true when the same bytes were already a maneuver of this campaign")


class ModelAccepted(BaseModel):
    model_id: int
    job_id: int


class JobPublic(BaseModel):
    id: int
    kind: str
    state: str
    progress: float
    stage: str
    attempts: int
    max_attempts: int
    error: str | None
    worker_id: str | None = Field(None, description="the worker running the job (host:pid:id), or that ran it last")
    maneuver_id: int | None
    model_id: int | None
    created_at: str | None
    started_at: str | None
    finished_at: str | None
    events: list[dict] = Field(default_factory=list)


class ErrorOut(BaseModel):
    """Every error of the API: what went wrong, in one message, and the HTTP status again."""

    message: str
    status: int


#: the error answers any route may give, documented on every route of the API
ERROR_RESPONSES = {
    400: {"model": ErrorOut, "description": "a malformed request"},
    401: {"model": ErrorOut, "description": "no token, or one that is not known"},
    403: {"model": ErrorOut, "description": "the token's role may not do this"},
    404: {"model": ErrorOut, "description": "no such resource"},
    409: {"model": ErrorOut, "description": "the resource is not in a state that allows this"},
    413: {"model": ErrorOut, "description": "the upload is over the size limit"},
    422: {"model": ErrorOut, "description": "the request or the uploaded file is not valid (the message names the problem)"},
}
