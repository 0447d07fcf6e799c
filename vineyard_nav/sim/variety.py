"""Scenario settings for vegetation variety: uneven vines, leafless winter vines, cover crops.

Every default reproduces the uniform summer vineyard the simulator started with, so a scenario
file that does not mention these settings builds exactly the world it always built. They live
beside scenario.py (which nests them) to keep each module short.
"""

from __future__ import annotations

from dataclasses import dataclass

# vsp: vertical shoot positioning, a narrow trained wall; hedge: a taller, wider, box-trimmed
# wall filled across its width; sprawl: shoots left to hang from a high wire, so the canopy
# widens upward and is narrow at rover height.
TRELLIS_FORMS = ("vsp", "hedge", "sprawl")
# green: fresh growth; dry: summer-dry, yellow-brown; flowering: green with white, yellow and
# purple flower specks.
GRASS_COLOURINGS = ("green", "dry", "flowering")


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


@dataclass(frozen=True)
class VarietySettings:
    """Plant-to-plant variation of the vines; zero everywhere is a row of identical twins.

    vigour_spread is the standard deviation of a per-plant vigour scale around 1 (vigour sizes
    the canopy band, its width and its leaf density); weak_fraction is the share of weak vines
    with vigour 0.25-0.55; width_spread and height_spread vary canopy width (relative) and the
    canopy bottom and top (metres) per plant; lumpiness (0-1) makes blobs uneven in size and
    shape; trunk_lean_deg is the largest tilt of a trunk from vertical.
    """

    vigour_spread: float = 0.0
    weak_fraction: float = 0.0
    width_spread: float = 0.0
    height_spread: float = 0.0
    lumpiness: float = 0.0
    trunk_lean_deg: float = 0.0

    def __post_init__(self) -> None:
        _require(0.0 <= self.vigour_spread <= 0.5, "plants.variety.vigour_spread in [0, 0.5]")
        _require(0.0 <= self.weak_fraction <= 0.6, "plants.variety.weak_fraction in [0, 0.6]")
        _require(0.0 <= self.width_spread <= 0.5, "plants.variety.width_spread in [0, 0.5]")
        _require(0.0 <= self.height_spread <= 0.4, "plants.variety.height_spread in [0, 0.4] m")
        _require(0.0 <= self.lumpiness <= 1.0, "plants.variety.lumpiness must be in [0, 1]")
        _require(0.0 <= self.trunk_lean_deg <= 30.0, "plants.variety.trunk_lean_deg in [0, 30]")

    @property
    def uniform_canopy(self) -> bool:
        """True when every canopy is drawn from the plant settings alone."""
        return not (self.vigour_spread or self.weak_fraction or self.width_spread
                    or self.height_spread)


@dataclass(frozen=True)
class LeaflessSettings:
    """Winter vines after leaf fall: no canopy, only wood on the trellis.

    The trunk rises to a cordon, a thin woody arm trained along the row on its wire at
    cordon_height above the ground; canes_per_plant thin canes rise from the cordon, each about
    cane_length long. Trunks and cordons are solid; canes are whippy and are driven through.
    """

    enabled: bool = False
    cordon_height: float = 0.95
    cordon_radius: float = 0.03
    canes_per_plant: int = 4
    cane_length: float = 0.7
    cane_radius: float = 0.008

    def __post_init__(self) -> None:
        _require(0.3 <= self.cordon_height <= 2.5, "plants.leafless.cordon_height in [0.3, 2.5]")
        _require(0.005 <= self.cordon_radius <= 0.1, "plants.leafless.cordon_radius invalid")
        _require(0 <= self.canes_per_plant <= 20, "plants.leafless.canes_per_plant in [0, 20]")
        _require(0.05 <= self.cane_length <= 2.0, "plants.leafless.cane_length in [0.05, 2] m")
        _require(0.002 <= self.cane_radius <= 0.03, "plants.leafless.cane_radius invalid")


@dataclass(frozen=True)
class CoverCropSettings:
    """A sown cover crop: dense blades (density per square metre) in the lanes between rows.

    Blade heights spread uniformly over [(1 - height_spread) * height, height]; band is the
    share of each lane's width that is sown (the rest, under the vines, is a bare strip);
    side_lanes is how many lanes beside the driven one are sown on each side.
    """

    density: float = 0.0
    height: float = 0.25
    height_spread: float = 0.5
    colour: str = "green"
    band: float = 1.0
    side_lanes: int = 1

    def __post_init__(self) -> None:
        _require(0.0 <= self.density <= 800.0, "grass.cover_crop.density in [0, 800] per m^2")
        _require(0.03 <= self.height <= 0.6, "grass.cover_crop.height in [0.03, 0.6] m")
        _require(0.0 <= self.height_spread <= 0.9, "grass.cover_crop.height_spread in [0, 0.9]")
        _require(self.colour in GRASS_COLOURINGS,
                 f"grass.cover_crop.colour must be one of {GRASS_COLOURINGS}")
        _require(0.1 <= self.band <= 1.0, "grass.cover_crop.band must be in [0.1, 1]")
        _require(0 <= self.side_lanes <= 4, "grass.cover_crop.side_lanes must be in [0, 4]")
