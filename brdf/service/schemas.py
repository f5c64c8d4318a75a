"""Request and response bodies of the v1 API (pydantic models, published in OpenAPI)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .catalog import DESCRIPTION_MAX_LENGTH, ID_MAX_LENGTH, ID_PATTERN
from .catalog.scenes import MAX_SCENE_WAVELENGTHS

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3, description="x, y, z")]
MaterialId = Annotated[str, Field(pattern=ID_PATTERN, min_length=1, max_length=ID_MAX_LENGTH,
                                  description=f"1 to {ID_MAX_LENGTH} of A-Z a-z 0-9 . _ -, not only dots")]
Operation = Literal["eval", "sample", "pdf"]
Wavelength = Annotated[float, Field(ge=360.0, le=830.0, description="nm")]
MaxError = Annotated[float, Field(gt=0.0, lt=1.0, description="budget of the error E (projected relative RMSE of "
                                                               "luminance), in the open interval (0, 1)")]
Optimize = Literal["eval", "sample", "memory"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Error(BaseModel):
    detail: Any = Field(description="what was wrong with the request")


class PairsRequest(_Strict):
    """Direction pairs for eval and pdf (a single row on either side broadcasts)."""

    wi: list[Vec3] = Field(description="directions towards the light, local frame (+z normal)")
    wo: list[Vec3] = Field(description="directions towards the viewer, local frame")


class SampleRequest(_Strict):
    """Outgoing directions and either uniforms ``u`` or a ``seed`` (and ``count``)."""

    wo: list[Vec3]
    u: list[Vec3] | None = Field(None, description="uniforms in [0, 1): lobe choice, then direction")
    seed: int | None = Field(None, ge=0, le=2**63 - 1, description="seed for server-drawn uniforms")
    count: int | None = Field(None, ge=1, description="samples to draw with seed (wo: 1 row or count rows)")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.u is None) == (self.seed is None):
            raise ValueError("give exactly one of u or seed")
        if self.count is not None and self.seed is None:
            raise ValueError("count requires seed")
        return self


class EvalResponse(BaseModel):
    value: list[list[float]] = Field(description="f_r (1/sr) per pair and channel; f cos theta_i with ?cosine=true")


class PdfResponse(BaseModel):
    pdf: list[float] = Field(description="solid-angle density (1/sr)")


class EvalPdfResponse(BaseModel):
    value: list[list[float]] = Field(description="f_r (1/sr) per pair and channel, as eval answers it")
    pdf: list[float] = Field(description="solid-angle density (1/sr) of sample(wo) returning wi, as pdf answers it")


class SampleResponse(BaseModel):
    wi: list[list[float]]
    pdf: list[float]
    weight: list[list[float]] = Field(description="f cos theta_i / pdf per channel; 0 for a failed sample")


class MaterialCreate(_Strict):
    id: MaterialId
    spec: dict[str, Any] = Field(description='a model spec, {"model": NAME, ...parameters}')
    description: str = Field("", max_length=DESCRIPTION_MAX_LENGTH)


class MaterialSummary(BaseModel):
    id: str
    model: str
    description: str
    channels: int
    loaded: bool


class MaterialDetail(MaterialSummary):
    spec: dict[str, Any]
    active_spec: dict[str, Any] | None = None
    origin: str
    statistics: dict[str, Any]
    choice: dict[str, Any] | None = Field(None, description="for an \"auto\" spec, what was chosen within its "
                                          "max_error: representation, shape, E and its upper bound, confidence, "
                                          "bytes, expected rate, and every candidate considered")


class SceneRequest(_Strict):
    """The materials a scene uses and what it needs of them."""

    materials: list[MaterialId] = Field(min_length=1, max_length=10_000)
    needs: list[Operation] = Field(default_factory=lambda: ["eval", "sample", "pdf"])
    channels: Literal["rgb"] | Annotated[list[Wavelength], Field(min_length=1, max_length=MAX_SCENE_WAVELENGTHS)] = Field(
        "rgb", description="\"rgb\": each material's own channels; or one channel per wavelength (nm), at most "
                           f"{MAX_SCENE_WAVELENGTHS}, answered by derived materials where they differ from a material's own")
    max_error: MaxError | None = Field(None, description="answer every material in the cheapest representation whose "
                                       "E is shown within this budget (95 % confidence), as a derived material "
                                       "<id>.auto-<hash>; none: each material as it is")
    budgets: dict[MaterialId, MaxError] = Field(default_factory=dict, description="max_error per material named in "
                                                "materials, overriding the scene's")
    optimize: Optimize = Field("eval", description="the cost the budgeted choice minimises: eval or sample rate, "
                                                   "or memory")


class SceneChoice(BaseModel):
    representation: str = Field(description="table, adaptive, analytic or exact")
    shape: list[int] | None = None
    interpolation: str | None = None
    fit_model: str | None = None
    error: float = Field(description="E measured on pairs independent of the build")
    error_upper: float = Field(description="one-sided upper confidence bound of E")
    confidence: float
    max_error: float
    optimize: str
    bytes: int
    rate_M_per_s: dict[str, float] = Field(description="expected eval and sample rates (the cost model)")
    fallback: bool = Field(description="nothing cheaper was shown within the budget: the exact source answers")
    cached: bool = Field(description="the choice was read from the store of choices (nothing measured)")
    note: str


class SceneMaterial(BaseModel):
    id: str = Field(description="the id answering with the scene's channels: the named material, or where the "
                                "channels differ from its own a derived material <id>.nm<C>-<hash> (the same for "
                                "the same material and wavelengths); the named material is left unchanged")
    base: str = Field(description="the id the scene named")
    derived: bool = Field(description="whether id is a derived material")
    channels: int
    needs: list[str]
    load_seconds: float = Field(description="building the BRDF (0 if it was loaded already)")
    prepare_seconds: float = Field(description="building what the needs use (sampling structures)")
    choose_seconds: float = Field(0.0, description="choosing the representation within the budget (0 without one)")
    memory_bytes: int
    choice: SceneChoice | None = Field(None, description="with a budget: what was chosen")


class SceneResponse(BaseModel):
    materials: list[SceneMaterial]
    seconds: float
    memory_bytes: int
    loaded: list[str] = Field(description="every material now held in memory")
