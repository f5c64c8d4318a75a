"""The lit sphere: a small, deterministic picture of a BRDF, and ``brdf render``.

What the image is
-----------------
The material-preview sphere of measured-BRDF work (Matusik, Pfister, Brand and McMillan 2003,
"A Data-Driven Reflectance Model", whose MERL materials are shown as spheres; BRDF Explorer's
lit sphere): a unit sphere seen by an orthographic camera looking down -z, lit by directional
lights only, so that each pixel is the closed-form sum

    L_o(x) = sum_l f(wi_l, wo) cos(theta_i,l) E_l          (cos clamped at 0)

with no visibility, no interreflection and no sampling noise: the same BRDF gives the same
image to the last bit, and two BRDFs give images whose difference is the BRDF's difference
seen at the pairs (wi, wo) a viewer of a sphere sees.

Geometry (camera / world frame: x right, y up, z towards the camera)
--------------------------------------------------------------------
* Pixel (row i, column j) of a ``size`` x ``size`` image has its centre at
  x = (2 j + 1) / size - 1, y = 1 - (2 i + 1) / size (row 0 at the top). Pixels whose centre
  lies inside the unit disc (x^2 + y^2 < 1) see the sphere point n = (x, y, sqrt(1 - x^2 - y^2));
  every other pixel is 0.
* The viewer direction is wo = +z for every pixel (orthographic camera).
* The local shading frame of a pixel (:mod:`brdf.models.base`: normal +z, tangent +x) has
  normal n, tangent t = the projection of world x onto the tangent plane,
  (x - (x.n) n) / |x - (x.n) n| (well defined inside the disc, where n != +-x), and bitangent
  b = n x t. For an anisotropic model the tangent (its alpha_x / u direction) therefore runs
  left to right across the image, along the sphere's lines of latitude about the y axis.
  A world vector v is (v.t, v.b, v.n) in that frame.

Lights (:data:`DEFAULT_LIGHT`, :data:`KEY_IRRADIANCE`, :data:`ENVIRONMENT`)
--------------------------------------------------------------------------
* A key light: the direction ``light = (theta, phi)`` in degrees in the camera frame,
  (sin theta cos phi, sin theta sin phi, cos theta): theta from the viewer's axis +z, phi from +x
  towards +y. Default (45, 135): 45 degrees off the view axis from the upper left, the usual key
  light of a preview. Irradiance 1 (white: every channel alike).
* A fixed environment of nine white directional lights approximating a sky above (+y) and a
  dim ground below: the zenith (+y, 0.15), four lights at 45 degrees elevation around the
  y axis (0.10 each), and four at 45 degrees below the horizon (0.03 each). Lights behind the
  sphere (z < 0) reach only its rim.

Output and display
------------------
:func:`lit_sphere` returns linear float32 (size, size, C) values (C = ``brdf.channels``: 3 for
RGB, one per wavelength for spectral models). :func:`to_display` tone-maps for a screen (an
exposure that puts the sphere's 99.5th-percentile luminance at 1, then the extended Reinhard
operator with white point 1.5, then the sRGB encoding), :func:`write_png` writes that as an
8-bit RGB PNG with the standard library alone (zlib and struct, following the PNG
specification), :func:`write_exr` writes the linear values as an OpenEXR image with the EXR
library the table files use. :func:`image_error` is the relative RMSE of luminance between two
such images, :func:`error_image` its per-pixel terms and :func:`false_colour` their picture.
"""

from __future__ import annotations

import json
import math
import operator
import os
import struct
import sys
import zlib

import numpy as np

from .metrics import luminance

#: default key light (theta, phi) in degrees, camera frame: 45 degrees off the view axis, upper left
DEFAULT_LIGHT = (45.0, 135.0)
#: irradiance of the key light (every channel)
KEY_IRRADIANCE = 1.0
_S = math.sqrt(0.5)
#: the fixed environment: (unit direction in the camera frame, irradiance), a sky above +y and a
#: dim ground below; 0.55 of sky and 0.12 of ground in all
ENVIRONMENT = (
    ((0.0, 1.0, 0.0), 0.15),  # zenith
    ((0.5, _S, 0.5), 0.10), ((-0.5, _S, 0.5), 0.10), ((-0.5, _S, -0.5), 0.10), ((0.5, _S, -0.5), 0.10),
    ((0.5, -_S, 0.5), 0.03), ((-0.5, -_S, 0.5), 0.03), ((-0.5, -_S, -0.5), 0.03), ((0.5, -_S, -0.5), 0.03),
)
#: the default image size and the sizes accepted
DEFAULT_SIZE = 256
MIN_SIZE, MAX_SIZE = 8, 2048
#: tone mapping: the luminance percentile (over the sphere) put at 1, and the Reinhard white point
EXPOSURE_PERCENTILE = 99.5
WHITE_POINT = 1.5


# -- geometry ------------------------------------------------------------------------------
def check_size(size) -> int:
    """``size`` as an int in [MIN_SIZE, MAX_SIZE]; ValueError otherwise."""
    try:
        if isinstance(size, bool):
            raise TypeError
        n = operator.index(size)
    except TypeError:
        raise ValueError(f"size: expected an integer from {MIN_SIZE} to {MAX_SIZE}, got {size!r}") from None
    if not MIN_SIZE <= n <= MAX_SIZE:
        raise ValueError(f"size: expected an integer from {MIN_SIZE} to {MAX_SIZE}, got {n}")
    return n


def check_light(light) -> tuple[float, float]:
    """``light`` as finite (theta, phi) degrees with 0 <= theta <= 180; ValueError otherwise."""
    try:
        theta, phi = (float(v) for v in light)
    except (TypeError, ValueError):
        raise ValueError(f"light: expected (theta, phi) in degrees, got {light!r}") from None
    if not (math.isfinite(theta) and math.isfinite(phi)):
        raise ValueError(f"light: theta and phi must be finite, got {light!r}")
    if not 0.0 <= theta <= 180.0:
        raise ValueError(f"light: theta must be within [0, 180] degrees, got {theta:g}")
    return theta, phi


def light_direction(light) -> np.ndarray:
    """Unit camera-frame direction (3,) of ``light`` = (theta, phi) in degrees."""
    theta, phi = (math.radians(v) for v in check_light(light))
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)])


def disc_mask(size: int) -> np.ndarray:
    """(size, size) bool: pixels whose centre lies inside the sphere's disc."""
    x, y = _pixel_centres(check_size(size))
    return x * x + y * y < 1.0


def _pixel_centres(size: int):
    c = (2.0 * np.arange(size) + 1.0) / size - 1.0
    return c[None, :], -c[:, None]  # x by column, y by row (row 0 at the top)


def sphere_frames(size: int):
    """The sphere's pixels: ``mask`` (size, size) and, for the M pixels inside it in row-major
    order, normals n, tangents t and bitangents b, each (M, 3) in the camera frame."""
    size = check_size(size)
    mask = disc_mask(size)
    x, y = _pixel_centres(size)
    x, y = np.broadcast_to(x, mask.shape)[mask], np.broadcast_to(y, mask.shape)[mask]
    n = np.stack([x, y, np.sqrt(np.maximum(1.0 - x * x - y * y, 0.0))], axis=1)
    t = np.zeros_like(n)
    t[:, 0] = 1.0
    t -= n[:, :1] * n  # x - (x.n) n, as (x.n) = n_x
    t /= np.linalg.norm(t, axis=1)[:, None]
    b = np.cross(n, t)
    return mask, n, t, b


def _lights(light, environment):
    key = light_direction(DEFAULT_LIGHT if light is None else light)
    out = [(key, KEY_IRRADIANCE)]
    for direction, irradiance in environment:
        d = np.asarray(direction, dtype=np.float64)
        norm = np.linalg.norm(d)
        if d.shape != (3,) or not np.isfinite(norm) or norm == 0 or not math.isfinite(irradiance):
            raise ValueError(f"environment: bad light {direction!r}, {irradiance!r}")
        out.append((d / norm, float(irradiance)))
    return out


# -- the image -------------------------------------------------------------------------------
def lit_sphere(brdf, size: int = DEFAULT_SIZE, light: tuple[float, float] | None = None, *,
               environment=ENVIRONMENT) -> np.ndarray:
    """The lit sphere of ``brdf`` (see the module docstring): linear (size, size, C) float32.

    Parameters
    ----------
    brdf : any :class:`brdf.models.base.BRDF` (a model, a table, a neural fit)
    size : image width and height in pixels, MIN_SIZE to MAX_SIZE
    light : key light (theta, phi) in degrees, camera frame; None for :data:`DEFAULT_LIGHT`
    environment : the (direction, irradiance) lights added to the key light; default
        :data:`ENVIRONMENT`, ``()`` for the key light alone

    One ``brdf.eval`` call per light, over the pixels that light reaches (n.l > 0); 0 outside
    the disc. ValueError for a bad ``size`` or ``light``.
    """
    mask, n, t, b = sphere_frames(size)
    lights = _lights(light, environment)
    channels = int(brdf.channels)
    wo = np.stack([t[:, 2], b[:, 2], n[:, 2]], axis=1)  # +z in each pixel's frame
    radiance = np.zeros((n.shape[0], channels))
    for direction, irradiance in lights:
        wi = np.stack([t @ direction, b @ direction, n @ direction], axis=1)
        lit = np.flatnonzero(wi[:, 2] > 0.0)
        if len(lit) == 0 or irradiance == 0.0:
            continue
        f = np.asarray(brdf.eval(wi[lit], wo[lit]), dtype=np.float64).reshape(len(lit), channels)
        radiance[lit] += f * (wi[lit, 2] * irradiance)[:, None]
    image = np.zeros(mask.shape + (channels,), dtype=np.float32)
    image[mask] = radiance
    return image


def _luminance_image(image) -> np.ndarray:
    image = np.asarray(image, dtype=np.float64)
    if image.ndim == 2:
        image = image[..., None]
    if image.ndim != 3 or image.shape[2] < 1:
        raise ValueError(f"expected an (H, W, C) image, got shape {image.shape}")
    return luminance(image.reshape(-1, image.shape[2])).reshape(image.shape[:2])


def _sphere_pixels(shape) -> np.ndarray:
    """The disc for a square image; every pixel otherwise."""
    h, w = shape[:2]
    if h == w and MIN_SIZE <= h <= MAX_SIZE:
        return disc_mask(h)
    return np.ones((h, w), dtype=bool)


def _check_pair(image, reference):
    image, reference = np.asarray(image), np.asarray(reference)
    if image.shape != reference.shape:
        raise ValueError(f"images differ in shape: {image.shape} and {reference.shape}")
    return _luminance_image(image), _luminance_image(reference), _sphere_pixels(image.shape)


def image_error(image, reference) -> float:
    """Relative RMSE of luminance over the sphere's pixels, sqrt(sum (Y' - Y)^2 / sum Y^2),
    Y' of ``image`` and Y of ``reference`` (:func:`brdf.tabulate.metrics.luminance`): 0 for
    identical images, e for ``image = (1 + e) reference``, inf if the reference is black and
    the image is not. Pixels outside the disc (square images) are left out."""
    y2, y, disc = _check_pair(image, reference)
    num = float(np.sum((y2[disc] - y[disc]) ** 2))
    den = float(np.sum(y[disc] ** 2))
    return float(np.sqrt(num / den)) if den > 0 else (0.0 if num == 0 else float("inf"))


def error_image(image, reference) -> np.ndarray:
    """Per-pixel terms of :func:`image_error`: |Y' - Y| / sqrt(mean over the disc of Y^2),
    (H, W) float32, 0 outside the disc; their RMS over the disc is ``image_error``."""
    y2, y, disc = _check_pair(image, reference)
    rms = float(np.sqrt(np.mean(y[disc] ** 2))) if disc.any() else 0.0
    e = np.abs(y2 - y)
    e = e / rms if rms > 0 else np.where(e > 0, np.inf, 0.0)
    return np.where(disc, e, 0.0).astype(np.float32)


# -- display ---------------------------------------------------------------------------------
def auto_exposure(image) -> float:
    """The scale that puts the :data:`EXPOSURE_PERCENTILE` percentile of the luminance of the
    image's lit pixels (Y > 0) at 1; 1 for a black image."""
    y = _luminance_image(image)
    y = y[np.isfinite(y) & (y > 0)]
    if y.size == 0:
        return 1.0
    top = float(np.percentile(y, EXPOSURE_PERCENTILE))
    return 1.0 / top if top > 0 else 1.0


def srgb_encode(v) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) of linear values in [0, 1]."""
    v = np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * np.power(v, 1.0 / 2.4) - 0.055)


def to_display(image, exposure: float | None = None) -> np.ndarray:
    """Tone-map a linear image for a screen: uint8 (H, W, 3) sRGB.

    1. Colour: 3 channels are linear sRGB as they are; any other count (1, or a spectral
       image's one per wavelength) is shown as grey, its luminance (the channel mean,
       :func:`brdf.tabulate.metrics.luminance`) in all three.
    2. Exposure: values times ``exposure`` (default :func:`auto_exposure`, so a uniformly
       scaled image looks the same; pass one exposure to compare images fairly).
    3. The extended Reinhard operator per channel, x (1 + x / w^2) / (1 + x) with white point
       w = :data:`WHITE_POINT` (Reinhard et al. 2002, eq. 4): x = w maps to 1, highlights roll off.
    4. Clip to [0, 1], sRGB encode, round to 8 bits. Non-finite values show as black.
    """
    image = np.asarray(image, dtype=np.float64)
    if image.ndim == 2:
        image = image[..., None]
    if image.ndim != 3 or image.shape[2] < 1:
        raise ValueError(f"expected an (H, W, C) image, got shape {image.shape}")
    if image.shape[2] != 3:
        image = np.repeat(_luminance_image(image)[..., None], 3, axis=2)
    k = auto_exposure(image) if exposure is None else float(exposure)
    if not (math.isfinite(k) and k > 0):
        raise ValueError(f"exposure: expected a positive number, got {exposure!r}")
    x = np.where(np.isfinite(image), np.maximum(image, 0.0), 0.0) * k
    w2 = WHITE_POINT * WHITE_POINT
    mapped = x * (1.0 + x / w2) / (1.0 + x)
    return np.round(srgb_encode(mapped) * 255.0).astype(np.uint8)


#: the false-colour scale: log10 of the per-pixel error from FALSE_COLOUR_RANGE[0] to [1],
#: through these colours (evenly spaced stops: dark blue, blue, cyan, green, yellow, red, white)
FALSE_COLOUR_RANGE = (1e-4, 1.0)
FALSE_COLOUR_STOPS = np.array([
    [0, 0, 64], [0, 64, 255], [0, 200, 255], [0, 200, 0], [255, 230, 0], [230, 0, 0], [255, 255, 255],
], dtype=np.float64)


def false_colour(error_image, lo: float = FALSE_COLOUR_RANGE[0], hi: float = FALSE_COLOUR_RANGE[1]) -> np.ndarray:
    """uint8 (H, W, 3) picture of a per-pixel error image (e.g. :func:`error_image`).

    Scale: t = (log10 e - log10 lo) / (log10 hi - log10 lo), clipped to [0, 1], interpolated
    linearly through :data:`FALSE_COLOUR_STOPS` (dark blue at e <= lo = 1e-4, green near 1e-2,
    red near 0.3, white at e >= hi = 1); six stops for four decades. Pixels outside the disc
    of a square image are black; non-finite errors are white (as e >= hi).
    """
    e = np.asarray(error_image, dtype=np.float64)
    if e.ndim == 3 and e.shape[2] == 1:
        e = e[..., 0]
    if e.ndim != 2:
        raise ValueError(f"expected an (H, W) error image, got shape {e.shape}")
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ValueError(f"false_colour: expected 0 < lo < hi, got {lo!r}, {hi!r}")
    e = np.where(np.isfinite(e), np.abs(e), hi)
    with np.errstate(divide="ignore"):
        t = (np.log10(np.maximum(e, lo)) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
    t = np.clip(t, 0.0, 1.0) * (len(FALSE_COLOUR_STOPS) - 1)
    i = np.minimum(t.astype(int), len(FALSE_COLOUR_STOPS) - 2)
    frac = (t - i)[..., None]
    rgb = FALSE_COLOUR_STOPS[i] * (1.0 - frac) + FALSE_COLOUR_STOPS[i + 1] * frac
    rgb[~_sphere_pixels(e.shape)] = 0.0
    return np.round(rgb).astype(np.uint8)


# -- files -----------------------------------------------------------------------------------
def _temporary_name(path, tag: str) -> str:
    """A hidden name beside ``path`` with the same extension, unique to this process."""
    folder, name = os.path.split(os.path.abspath(os.fspath(path)))
    stem, ext = os.path.splitext(name)
    return os.path.join(folder, f".{stem}.{os.getpid()}.{tag}{ext}")


def _atomic(path, write) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then rename it into place (so a
    failure leaves no partial file and an old file untouched); OSError as raised."""
    path = os.fspath(path)
    tmp = _temporary_name(path, "tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bytes(rgb) -> bytes:
    """An 8-bit RGB PNG of uint8 (H, W, 3) ``rgb`` (PNG specification, ISO/IEC 15948: signature,
    IHDR with colour type 2, one zlib IDAT of rows each led by filter type 0, IEND; each chunk
    with its CRC-32), and an sRGB chunk saying the values are sRGB-encoded."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3 or 0 in rgb.shape:
        raise ValueError(f"expected a non-empty uint8 (H, W, 3) image, got {rgb.dtype} {rgb.shape}")
    h, w = rgb.shape[:2]
    rows = np.zeros((h, 1 + 3 * w), dtype=np.uint8)  # filter byte 0 (None) then the row
    rows[:, 1:] = rgb.reshape(h, 3 * w)
    return b"".join([
        b"\x89PNG\r\n\x1a\n",
        _png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)),
        _png_chunk(b"sRGB", b"\x00"),  # rendering intent: perceptual
        _png_chunk(b"IDAT", zlib.compress(rows.tobytes(), 9)),
        _png_chunk(b"IEND", b""),
    ])


def write_png(path, image, exposure: float | None = None) -> None:
    """Write ``image`` as an 8-bit sRGB PNG, atomically: a linear image is tone-mapped by
    :func:`to_display` (``exposure`` passed on); a uint8 (H, W, 3) image (already for display,
    e.g. :func:`false_colour`) is written as it is."""
    image = np.asarray(image)
    rgb = image if image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 \
        else to_display(image, exposure)
    data = png_bytes(rgb)

    def write(tmp):
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    _atomic(path, write)


def exr_channel_names(channels: int, wavelengths=None) -> list[str]:
    """R, G, B for 3 channels, Y for 1, ``<nm>nm`` per wavelength (as table files name them)
    when ``wavelengths`` are given, C0, C1, ... otherwise."""
    if wavelengths is not None:
        if len(wavelengths) != channels:
            raise ValueError(f"{len(wavelengths)} wavelengths for {channels} channels")
        return [f"{float(w):g}nm".replace(".", "_") for w in wavelengths]
    if channels == 3:
        return ["R", "G", "B"]
    if channels == 1:
        return ["Y"]
    return [f"C{i}" for i in range(channels)]


def write_exr(path, image, wavelengths=None, metadata: dict | None = None) -> None:
    """Write linear ``image`` (H, W, C) as a float32 OpenEXR image (ZIP, scanlines), atomically.

    Channels named by :func:`exr_channel_names`; header attributes ``brdfImage`` =
    ``lit-sphere/1``, ``units`` = ``radiance (directional lights of irradiance 1)`` and each
    ``metadata`` item as a string (JSON for non-strings).
    """
    import OpenEXR

    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 2:
        image = image[..., None]
    if image.ndim != 3 or 0 in image.shape:
        raise ValueError(f"expected a non-empty (H, W, C) image, got shape {image.shape}")
    names = exr_channel_names(image.shape[2], wavelengths)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "brdfImage": "lit-sphere/1", "units": "radiance (directional lights of irradiance 1)"}
    for key, value in (metadata or {}).items():
        header[str(key)] = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
    channels = {name: np.ascontiguousarray(image[..., c]) for c, name in enumerate(names)}
    _atomic(path, lambda tmp: OpenEXR.File(header, channels).write(tmp))


# -- brdf render -----------------------------------------------------------------------------
def resolve(source: str):
    """(id, BRDF) of a SOURCE as ``brdf bake`` takes it (:func:`brdf.tabulate.cli.expand_source`:
    a .json material, a .binary/.exr table, or an id known to the resolvers: the `brdf`
    command registers the service's catalog as one). ValueError naming the source otherwise."""
    from brdf import models

    from .cli import expand_source
    from .tables.io import load

    jobs = expand_source(source)
    if len(jobs) != 1:
        raise ValueError(f"{source}: holds {len(jobs)} materials; render takes exactly one")
    job = jobs[0]
    return job.id, (load(job.path) if job.path is not None else models.from_spec(job.spec))


def parse_light(text: str) -> tuple[float, float]:
    from .cli import UsageError

    try:
        parts = text.split(",")
        if len(parts) != 2:
            raise ValueError
        return check_light([float(p) for p in parts])
    except ValueError:
        raise UsageError(f"--light: expected THETA,PHI in degrees with 0 <= THETA <= 180, got {text!r}") from None


def _check_output(path: str, ext: str, flag: str) -> None:
    from .cli import UsageError

    if not path.lower().endswith(ext):
        raise UsageError(f"{flag}: expected a {ext} file name, got {path!r}")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{flag}: no such folder {folder!r}")
    if os.path.isdir(path):
        raise UsageError(f"{flag}: {path!r} is a folder")
    if not os.access(folder, os.W_OK):
        raise UsageError(f"{flag}: cannot write in {folder!r}")


def run_render(args) -> int:
    """``brdf render SOURCE --out X.png [--light THETA,PHI] [--exr X.exr] [--size N]``."""
    from .cli import UsageError

    light = DEFAULT_LIGHT if args.light is None else parse_light(args.light)
    try:
        size = check_size(int(args.size))
    except ValueError:
        raise UsageError(f"--size: expected an integer from {MIN_SIZE} to {MAX_SIZE}, got {args.size!r}") from None
    _check_output(args.out, ".png", "--out")
    if args.exr is not None:
        _check_output(args.exr, ".exr", "--exr")
    try:
        material_id, brdf = resolve(args.source)
        image = lit_sphere(brdf, size=size, light=light)
    except ValueError as e:
        raise UsageError(str(e)) from None
    # every output is made under a temporary name first and renamed into place only when all
    # are made: a failed command leaves no partial file and changes no existing one
    outputs = [("--out", args.out, lambda tmp: write_png(tmp, image))]
    if args.exr is not None:
        meta = {"brdfSource": material_id, "brdfLight": list(light)}
        outputs.append(("--exr", args.exr, lambda tmp: write_exr(
            tmp, image, wavelengths=getattr(brdf, "wavelengths", None), metadata=meta)))
    made = []
    try:
        for flag, path, write in outputs:
            tmp = _temporary_name(path, "part")
            made.append(tmp)
            try:
                write(tmp)
            except (OSError, RuntimeError) as e:
                raise UsageError(f"{flag}: cannot write {path}: {getattr(e, 'strerror', None) or e}") from None
        for (flag, path, _), tmp in zip(outputs, made):
            os.replace(tmp, path)
    finally:
        for tmp in made:
            if os.path.exists(tmp):
                os.remove(tmp)
    for _, path, _ in outputs:
        print(f"wrote {path}", file=sys.stderr)
    return 0


def add_command(sub) -> None:
    """Register ``brdf render`` on the ``brdf`` subcommands ``sub``."""
    render = sub.add_parser("render", help="render a material's lit sphere to PNG (and EXR)",
                            description="Render the lit sphere of a material (orthographic view, a key "
                                        "light and a fixed sky/ground environment) as a tone-mapped "
                                        "PNG and, with --exr, as linear float EXR.")
    render.add_argument("source", metavar="SOURCE", help=".json material, .binary/.exr table, or material id")
    render.add_argument("--out", required=True, metavar="X.png", help="tone-mapped PNG to write")
    render.add_argument("--exr", default=None, metavar="X.exr", help="linear float32 EXR to write too")
    render.add_argument("--light", default=None, metavar="THETA,PHI",
                        help=f"key light direction in degrees, camera frame (default "
                             f"{DEFAULT_LIGHT[0]:g},{DEFAULT_LIGHT[1]:g})")
    render.add_argument("--size", default=str(DEFAULT_SIZE), metavar="N",
                        help=f"image width and height in pixels ({MIN_SIZE}..{MAX_SIZE})")
    render.set_defaults(func=run_render)
