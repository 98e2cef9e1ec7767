"""``spcwarp scene``: make synthetic USD scenes (``scene make``) and describe a stage (``scene info``)."""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from spcwarp.cli.common import (
    add_choice,
    add_group,
    add_json,
    add_overwrite,
    add_vector,
    print_json,
    signature_default,
)
from spcwarp.core.atomic import output_file
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.photometry import MODELS
from spcwarp.core.validate import add_option, check_value, describe_range, field_info
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import SCENE_SUFFIXES, read_scene, write_scene
from spcwarp.scene.coverage import coverage_line
from spcwarp.scene.descent import DescentSettings, make_descent_scene
from spcwarp.scene.generate import (
    CRATERS_RANGE,
    DESIGNS,
    KINDS,
    MAX_IMAGE_PIXELS,
    RESOLUTION_RANGE,
    ROUGHNESS_RANGE,
    SEED_RANGE,
    SIZE_RANGE,
    Campaign,
    check_body_options,
    check_seed,
    elongated,
    make_scene,
    terrain,
)

SEED = signature_default(make_scene, "seed")
"""Default ``--seed``: :func:`~spcwarp.scene.generate.make_scene`'s (read once, at import)."""

ROUGHNESS = signature_default(terrain, "roughness_rms")
"""Default ``--roughness`` of the terrain patch (metres): :func:`~spcwarp.scene.generate.terrain`'s."""

DESCENT_ICQ_Q = 16
"""ICQ resolution of the cell model (:mod:`spcwarp.gravity.cells`) a descent is integrated in."""

CAMPAIGNS = (*DESIGNS, "descent")
"""``--campaign`` choices: the designs of :class:`~spcwarp.scene.generate.Campaign` and the descent
(:mod:`spcwarp.scene.descent`)."""

SENSOR_OPTIONS = ("gain", "background", "read_noise", "electrons_per_dn", "bit_depth")
"""The :class:`~spcwarp.io.images.SensorModel` fields that are ``scene make`` options."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``scene make`` and ``scene info``."""
    ss = add_group(sub, "scene", "synthetic USD scenes: make one, or describe a stage")
    m = ss.add_parser(
        "make",
        help="generate a seeded synthetic body and observation campaign as a USD stage",
        description="Generate a body (rubble-pile: Itokawa-like; elongated: Eros-like; terrain: "
        "lunar-style patch) and a campaign (one image per time code) and write a USD stage.",
    )
    m.add_argument("kind", choices=KINDS)
    m.add_argument("--out", required=True, help="output stage (.usda text or .usdc binary)")
    add_overwrite(m)
    m.add_argument(
        "--seed",
        type=int,
        default=SEED,
        help=f"random seed; valid {describe_range(SEED_RANGE)} (default {SEED})",
    )
    add_option(m, Campaign, "n_images", "--images")
    body, terrain = SIZE_RANGE["body"], SIZE_RANGE["terrain"]
    m.add_argument(
        "--size",
        type=float,
        help=f"metres: body length (default 535 / 2000; valid {describe_range(body)}) or patch side "
        f"(default 256; valid {describe_range(terrain)})",
    )
    subdiv, spacing = RESOLUTION_RANGE["body"], RESOLUTION_RANGE["terrain"]
    m.add_argument(
        "--resolution",
        type=float,
        help=f"icosphere subdivisions for bodies (valid {describe_range(subdiv)}; default 5: 10242 vertices) "
        f"or vertex spacing in metres for terrain (valid {describe_range(spacing)}; default 0.5; "
        "3 .. 4097 vertices per side)",
    )
    m.add_argument(
        "--roughness",
        type=_ranged(ROUGHNESS_RANGE, "--roughness", float),
        metavar="METRES",
        help=f"terrain: RMS of the fractal height component over the patch, metres; valid "
        f"{describe_range(ROUGHNESS_RANGE)} (default {ROUGHNESS:g})",
    )
    m.add_argument(
        "--craters",
        type=_ranged(CRATERS_RANGE, "--craters", int),
        metavar="N",
        help=f"terrain, elongated: number of craters; valid {describe_range(CRATERS_RANGE)} (default: "
        f"terrain from its crater density, {signature_default(elongated, 'n_craters')} on the "
        "elongated body)",
    )
    side = int(MAX_IMAGE_PIXELS**0.5)
    add_vector(
        m,
        Campaign,
        "image_size",
        "--image-size",
        (1, 2),
        what="W[xH]",
        separators=",x",
        pad=2,
        help=f"image width and height, pixels, at most {side}x{side} in all",
    )
    add_option(m, Campaign, "focal_length")
    add_option(m, Campaign, "pixel_pitch")
    add_option(m, Campaign, "gsd_m", "--gsd")
    add_vector(
        m,
        Campaign,
        "range_m",
        "--range",
        (1, 2),
        what="MIN[,MAX]",
        pad=2,
        help="camera distance, metres (to the centre with --look-at center: above the body's bounding radius); "
        "with --campaign descent the heights above the surface at the last and first image "
        f"(default {','.join(f'{v:g}' for v in field_info(DescentSettings, 'range_m')[0])})",
    )
    add_vector(
        m,
        Campaign,
        "sun_azimuths_deg",
        "--sun-azimuths",
        None,
        what="A[,A...]",
        help="local Sun azimuths, cycled over the images",
    )
    add_vector(
        m,
        Campaign,
        "incidence_deg",
        "--incidence",
        (1, 2),
        what="MIN[,MAX]",
        pad=2,
        help="Sun incidence at the targets, MIN <= MAX",
    )
    add_vector(
        m,
        Campaign,
        "emission_deg",
        "--emission",
        (1, 2),
        what="MIN[,MAX]",
        pad=2,
        help="emission at the targets, MIN <= MAX",
    )
    add_choice(m, Campaign, "look_at", ["center", "target"], "--look-at", help="closed bodies: aim point")
    add_option(m, Campaign, "fill_fraction", "--fill")
    m.add_argument(
        "--campaign",
        dest="design",
        choices=CAMPAIGNS,
        default=field_info(Campaign, "design")[0],
        help="survey: --images images over stratified geometry; mapping (closed bodies): views added "
        "until every surface point is seen by --coverage usable images; descent (closed bodies): a "
        "ballistic approach in the body's gravity from the --range MAX to MIN height, --images images "
        f"at equal times, with LIDAR ranges (default {field_info(Campaign, 'design')[0]})",
    )
    add_option(m, DescentSettings, "density_kg_m3", "--density", metavar="RHO")
    add_option(m, DescentSettings, "lidar_noise_m", "--lidar-noise", metavar="METRES")
    add_option(m, DescentSettings, "duration_s", "--duration", metavar="SECONDS")
    add_option(m, Campaign, "coverage", metavar="N")
    add_option(m, Campaign, "max_images", metavar="N")
    add_option(m, Campaign, "map_half_size", metavar="Q")
    add_option(m, Campaign, "resolution_factor", metavar="F")
    add_option(m, Campaign, "interval_s", "--interval")
    period = field_info(Campaign, "spin_period_s")[0]
    m.add_argument(
        "--spin-period",
        type=float,
        default=period,
        help=f"seconds, in [1, inf]; inf = no spin (default {period:g} = {period / 3600:g} h)",
    )
    add_vector(
        m,
        Campaign,
        "pole_ra_dec_deg",
        "--pole",
        2,
        what="RA,DEC",
        help="spin pole in the stage frame, degrees (declination within [-90, 90])",
    )
    photometry = field_info(Campaign, "photometric_model")[0]
    m.add_argument(
        "--photometry",
        default=photometry,
        help=f"photometric model: {', '.join(MODELS)} (default {photometry})",
    )
    for name in SENSOR_OPTIONS:
        add_option(m, SensorModel, name)
    m.add_argument("--noise-seed", type=int, help="sensor noise seed (default: --seed)")
    m.set_defaults(func=_make)

    i = ss.add_parser("info", help="describe a USD stage as spcwarp reads it")
    i.add_argument("scene", help="USD stage")
    add_json(i, "machine-readable output")
    i.set_defaults(func=_info)


def _make(args: argparse.Namespace) -> int:
    # every option is checked before the output is claimed, and the output before any generation
    seed = check_seed(args.seed)
    noise_seed = seed if args.noise_seed is None else args.noise_seed
    sensor = SensorModel(seed=noise_seed, **{name: getattr(args, name) for name in SENSOR_OPTIONS})
    descent = args.design == "descent"
    campaign = Campaign(
        n_images=args.images,
        image_size=args.image_size,
        focal_length=args.focal_length,
        pixel_pitch=args.pixel_pitch,
        sun_azimuths_deg=args.sun_azimuths_deg,
        incidence_deg=args.incidence_deg,
        emission_deg=args.emission_deg,
        look_at=args.look_at,
        range_m=None if descent else args.range_m,
        gsd_m=args.gsd,
        fill_fraction=args.fill,
        interval_s=args.interval,
        spin_period_s=args.spin_period,
        pole_ra_dec_deg=args.pole_ra_dec_deg,
        photometric_model=args.photometry,
        sensor=sensor,
        design="survey" if descent else args.design,
        coverage=args.coverage,
        max_images=args.max_images,
        map_half_size=args.map_half_size,
        resolution_factor=args.resolution_factor,
    )
    check_body_options(args.kind, args.size, args.resolution, roughness=args.roughness, craters=args.craters)
    settings = None
    if descent:
        if args.kind == "terrain":
            raise SpcwarpError("--campaign: the descent design needs a closed body (rubble-pile, elongated)")
        extra = {} if args.range_m is None else {"range_m": args.range_m}
        settings = DescentSettings(
            n_images=args.images,
            density_kg_m3=args.density,
            lidar_noise_m=args.lidar_noise,
            duration_s=args.duration,
            **extra,
        )
    if campaign.design == "mapping" and args.kind == "terrain":
        raise SpcwarpError(
            "--campaign: the mapping design covers closed bodies (rubble-pile, elongated); "
            "the terrain patch takes the survey"
        )
    res = args.resolution
    if res is not None and args.kind != "terrain":
        res = int(res)
    body = {}  # only the options given, so a default scene records what it always did
    if args.roughness is not None:
        body["roughness_rms"] = args.roughness
    if args.craters is not None:
        body["n_craters"] = args.craters
    with output_file(args.out, overwrite=args.overwrite) as tmp:  # checked and locked before the work
        if tmp.suffix.lower() not in SCENE_SUFFIXES:
            raise SpcwarpError(f"{args.out}: scene files must end in {', '.join(SCENE_SUFFIXES)} (--out)")
        if descent:
            scene = make_descent_scene(
                args.kind,
                seed=seed,
                campaign=campaign,
                settings=settings,
                field_of=_cell_field,
                size=args.size,
                resolution=res,
                **body,
            )
        else:
            scene = make_scene(
                args.kind, seed=seed, campaign=campaign, size=args.size, resolution=res, **body
            )
        write_scene(scene, tmp)
    b = scene.body
    print(
        f"{args.out}: {args.kind} seed {seed}, {b.n_vertices} vertices, {b.n_triangles} triangles, "
        f"{len(scene.views)} images of {campaign.image_size[0]}x{campaign.image_size[1]}"
    )
    rec = scene.metadata.get("descent")
    if rec is not None:
        r = rec["true_range_m"]
        print(
            f"descent: density {rec['density_kg_m3']:g} kg/m^3, GM {rec['gm_m3_s2']:.6g} m^3/s^2, "
            f"heights {r[0]:.1f} -> {r[-1]:.1f} m over {rec['times_s'][-1]:g} s, "
            f"LIDAR noise {rec['lidar_noise_m']:g} m"
        )
    cov = scene.metadata.get("coverage")
    if cov is not None:
        print(coverage_line(cov))
        if not cov["met"]:
            short = round((1.0 - cov["fraction"]) * cov["n_points"])
            limit = (
                f"the --max-images limit of {campaign.max_images} was reached"
                if len(scene.views) >= campaign.max_images
                else "no further view helps the remaining points"
            )
            print(
                f"spcwarp: warning: --coverage {cov['required']} not reached: {short} of {cov['n_points']} "
                f"surface points have fewer images (min {cov['min']}); {limit}; raise --max-images, widen "
                "--incidence/--emission or lower --coverage",
                file=sys.stderr,
            )
    return 0


def _cell_field(body, density: float):
    """The body-frame acceleration of the homogeneous ``body`` of ``density``: the cell model of its ICQ
    resampling (q = :data:`DESCENT_ICQ_Q`), with the density scaled by ``V_body / V_icq`` so that the
    mass is exactly ``density * V_body`` (the resampling changes the volume by O(q^-2))."""
    from spcwarp.gravity.cells import GravityCellModel, gravity_field
    from spcwarp.shape.icq import import_mesh

    model = GravityCellModel.from_shape(import_mesh(body.to_trimesh(), DESCENT_ICQ_Q, unit="m", device="cpu"))
    rho = density * body.volume() / model.volume()

    def acceleration(points: np.ndarray) -> np.ndarray:
        return gravity_field(model, points, density=rho, device="cpu", threads=1).acceleration

    return acceleration


def _ranged(meta: dict, flag: str, kind: type):
    """An argparse type: a ``kind`` number inside the range ``meta``, else one line naming ``flag``."""

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        try:
            check_value(v, meta, flag)
        except SpcwarpError as exc:
            raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[1]) from None
        return v

    return parse


def describe(path: str) -> dict:
    """A JSON-ready summary of a stage: body size, and per view time, range, GSD and Sun geometry."""
    scene = read_scene(path)
    b = scene.body
    lo, hi = b.vertices.min(axis=0), b.vertices.max(axis=0)
    views = []
    for v in scene.views:
        c = v.camera
        dist = float(np.linalg.norm(c.position))
        boresight_to_center = math.degrees(
            math.acos(np.clip(-c.position @ c.axes[2] / max(dist, 1e-300), -1.0, 1.0))
        )
        phase = math.degrees(math.acos(np.clip(v.sun_direction @ (c.position / max(dist, 1e-300)), -1, 1)))
        views.append(
            {
                "name": v.name,
                "time_s": v.time_s,
                "distance_m": dist,
                "gsd_m_at_origin": c.gsd(dist),
                "size": [c.width, c.height],
                "phase_deg_at_origin": phase,
                "boresight_offset_deg": boresight_to_center,
                "sun_direction": [round(float(x), 6) for x in v.sun_direction],
                "photometric_model": v.photometric_model,
            }
        )
    return {
        "file": path,
        "meters_per_unit": scene.meters_per_unit,
        "up_axis": scene.up_axis,
        "vertices": b.n_vertices,
        "triangles": b.n_triangles,
        "extent_m": [float(x) for x in hi - lo],
        "albedo_range": [float(b.albedo.min()), float(b.albedo.max())],
        "spin": scene.spin.to_dict() if scene.spin else None,
        "sensor": scene.views[0].sensor.to_dict(),
        "metadata": scene.metadata,
        "views": views,
    }


def _info(args: argparse.Namespace) -> int:
    d = describe(args.scene)
    if args.json:
        print_json(d)
        return 0
    print(f"{d['file']}: metersPerUnit {d['meters_per_unit']}, up axis {d['up_axis']}")
    kind = d["metadata"].get("kind", "?")
    print(
        f"body: {kind}, {d['vertices']} vertices, {d['triangles']} triangles, extent "
        + " x ".join(f"{x:.1f}" for x in d["extent_m"])
        + " m"
    )
    print(f"albedo {d['albedo_range'][0]:.3f} .. {d['albedo_range'][1]:.3f}; sensor {d['sensor']}")
    print(f"{len(d['views'])} views:")
    print(f"  {'name':<16} {'time_s':>10} {'dist_m':>10} {'gsd_m':>8} {'phase':>6}  size")
    for v in d["views"]:
        print(
            f"  {v['name']:<16} {v['time_s']:>10.1f} {v['distance_m']:>10.1f} {v['gsd_m_at_origin']:>8.3f} "
            f"{v['phase_deg_at_origin']:>6.1f}  {v['size'][0]}x{v['size'][1]}"
        )
    return 0
