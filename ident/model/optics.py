"""Line-of-sight: angular resolution and tracking tolerance of each optical band."""

from __future__ import annotations

from dataclasses import dataclass

from ident.errors import InputError


@dataclass(frozen=True)
class OpticalBand:
    """One imaging channel of the turret.

    Attributes
    ----------
    name : str
    pixels : tuple of int
        Sensor format (columns, rows).
    pixel_pitch_m, focal_length_m, aperture_m : float
        Pixel pitch p, focal length f and aperture diameter D (m).
    wavelength_min_m, wavelength_max_m : float
        Spectral band (m).
    """

    name: str
    pixels: tuple[int, int]
    pixel_pitch_m: float
    focal_length_m: float
    aperture_m: float
    wavelength_min_m: float
    wavelength_max_m: float

    def __post_init__(self) -> None:
        for field in ("pixel_pitch_m", "focal_length_m", "aperture_m", "wavelength_min_m", "wavelength_max_m"):
            if not getattr(self, field) > 0:
                raise InputError(f"optics.bands[{self.name}].{field}: must be positive")
        if self.wavelength_max_m < self.wavelength_min_m:
            raise InputError(f"optics.bands[{self.name}].wavelength_max_m: smaller than wavelength_min_m")

    @property
    def pixel_ifov_rad(self) -> float:
        """Angle one pixel subtends, p / f (rad)."""
        return self.pixel_pitch_m / self.focal_length_m

    @property
    def diffraction_limit_rad(self) -> float:
        """Rayleigh limit 1.22 λ/D at the band's longest wavelength (rad)."""
        return 1.22 * self.wavelength_max_m / self.aperture_m

    @property
    def resolution_rad(self) -> float:
        """Angular resolution: the coarser of pixel IFOV and diffraction limit (rad)."""
        return max(self.pixel_ifov_rad, self.diffraction_limit_rad)

    @property
    def limited_by(self) -> str:
        """``"pixel"`` or ``"diffraction"``: which of the two sets the resolution."""
        return "pixel" if self.pixel_ifov_rad >= self.diffraction_limit_rad else "diffraction"


@dataclass(frozen=True)
class TrackingWindow:
    """Template tracker: a template of ``template_px`` inside a search window of ``tolerance_px``.

    The template may move (tolerance − template)/2 pixels before the tracker loses lock.
    """

    template_px: int = 64
    tolerance_px: int = 192

    def __post_init__(self) -> None:
        if not 0 < self.template_px < self.tolerance_px:
            raise InputError("optics.tracking: need 0 < template_px < tolerance_px")

    @property
    def max_motion_px(self) -> float:
        """Image motion the tracker survives (pixels)."""
        return (self.tolerance_px - self.template_px) / 2.0

    def tolerance_rad(self, band: OpticalBand) -> float:
        """Largest line-of-sight jitter (rad) that keeps lock: max motion × pixel IFOV.

        The tracker works on pixels, so its tolerance is counted in pixels (p/f each) whichever of
        pixel and diffraction limits the resolution.
        """
        return self.max_motion_px * band.pixel_ifov_rad
