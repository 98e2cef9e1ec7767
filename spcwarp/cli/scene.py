"""``spcwarp scene``: make synthetic USD scenes (``scene make``) and describe a stage (``scene info``)."""

from __future__ import annotations

import argparse
import math

import numpy as np

from spcwarp.core.atomic import output_file
from spcwarp.core.errors import SpcwarpError
from spcwarp.core.jsonsafe import dumps
from spcwarp.core.validate import add_option
from spcwarp.io.images import SensorModel
from spcwarp.io.usd import SCENE_SUFFIXES, read_scene, write_scene
from spcwarp.scene.generate import KINDS, Campaign, check_body_options, check_seed, make_scene


def _floats(text: str, n: int | None = None, what: str = "value") -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.replace("x", ",").split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) not in ((n,) if n != 2 else (1, 2)):
        raise argparse.ArgumentTypeError(f"{what}: expected {n} numbers, got {text!r}")
    return vals


def _pair(what: str):
    def parse(text: str) -> tuple[float, float]:
        v = _floats(text, 2, what)
        return (v[0], v[-1])

    return parse


def _size(text: str) -> tuple[int, int]:
    v = _floats(text, 2, "--image-size")
    if any(not math.isfinite(x) or int(x) != x or x <= 0 for x in v):
        raise argparse.ArgumentTypeError(f"--image-size: expected W or WxH positive integers, got {text!r}")
    return (int(v[0]), int(v[-1]))


def _period(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds or inf, got {text!r}") from None


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``scene make`` and ``scene info``."""
    p = sub.add_parser("scene", help="synthetic USD scenes: make one, or describe a stage")
    ss = p.add_subparsers(dest="scene_command", metavar="SUBCOMMAND")
    d = Campaign()
    m = ss.add_parser(
        "make",
        help="generate a seeded synthetic body and observation campaign as a USD stage",
        description="Generate a body (rubble-pile: Itokawa-like; elongated: Eros-like; terrain: "
        "lunar-style patch) and a campaign (one image per time code) and write a USD stage.",
    )
    m.add_argument("kind", choices=KINDS)
    m.add_argument("--out", required=True, help="output stage (.usda text or .usdc binary)")
    m.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    m.add_argument("--seed", type=int, default=0, help="random seed, 0 .. 2**53 (default 0)")
    add_option(m, Campaign, "n_images", "--images")
    m.add_argument(
        "--size",
        type=float,
        help="metres: body length (default 535 / 2000; valid [0.01, 1e6]) or patch side "
        "(default 256; valid [0.01, 1e4])",
    )
    m.add_argument(
        "--resolution",
        type=float,
        help="icosphere subdivisions for bodies (0 .. 8; default 5: 10242 vertices) or vertex spacing in "
        "metres for terrain (default 0.5; 3 .. 4097 vertices per side)",
    )
    m.add_argument(
        "--image-size",
        type=_size,
        default=d.image_size,
        help="W or WxH pixels, each 1 .. 16384, at most 8192x8192 in all (default "
        f"{d.image_size[0]}x{d.image_size[1]})",
    )
    add_option(m, Campaign, "focal_length")
    add_option(m, Campaign, "pixel_pitch")
    add_option(m, Campaign, "gsd_m", "--gsd")
    m.add_argument(
        "--range",
        type=_pair("--range"),
        help="camera distance MIN[,MAX] metres (to the centre with --look-at center: above the body's "
        "bounding radius)",
    )
    m.add_argument(
        "--sun-azimuths",
        type=lambda t: _floats(t, None, "--sun-azimuths"),
        default=d.sun_azimuths_deg,
        help="local Sun azimuths, degrees, cycled over the images (default "
        + ",".join(f"{a:g}" for a in d.sun_azimuths_deg)
        + ")",
    )
    m.add_argument(
        "--incidence",
        type=_pair("--incidence"),
        default=d.incidence_deg,
        help="MIN,MAX degrees, 0 <= MIN <= MAX < 90 (default {:g},{:g})".format(*d.incidence_deg),
    )
    m.add_argument(
        "--emission",
        type=_pair("--emission"),
        default=d.emission_deg,
        help="MIN,MAX degrees, 0 <= MIN <= MAX < 90 (default {:g},{:g})".format(*d.emission_deg),
    )
    m.add_argument(
        "--look-at",
        choices=("center", "target"),
        default=d.look_at,
        help=f"closed bodies: aim point (default {d.look_at})",
    )
    add_option(m, Campaign, "fill_fraction", "--fill")
    add_option(m, Campaign, "interval_s", "--interval")
    m.add_argument(
        "--spin-period",
        type=_period,
        default=d.spin_period_s,
        help=f"seconds, in [1, inf]; inf = no spin (default {d.spin_period_s:g} = 12.132 h)",
    )
    m.add_argument(
        "--pole",
        type=_pair("--pole"),
        default=d.pole_ra_dec_deg,
        help="RA,DEC degrees (default {:g},{:g})".format(*d.pole_ra_dec_deg),
    )
    m.add_argument(
        "--photometry", default=d.photometric_model, help=f"photometric model (default {d.photometric_model})"
    )
    add_option(m, SensorModel, "gain")
    add_option(m, SensorModel, "background")
    add_option(m, SensorModel, "read_noise")
    add_option(m, SensorModel, "electrons_per_dn")
    add_option(m, SensorModel, "bit_depth")
    m.add_argument("--noise-seed", type=int, help="sensor noise seed (default: --seed)")
    m.set_defaults(func=_make)

    i = ss.add_parser("info", help="describe a USD stage as spcwarp reads it")
    i.add_argument("scene", help="USD stage")
    i.add_argument("--json", action="store_true", help="machine-readable output")
    i.set_defaults(func=_info)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _make(args: argparse.Namespace) -> int:
    # every option is checked before the output is claimed, and the output before any generation
    seed = check_seed(args.seed)
    noise_seed = seed if args.noise_seed is None else args.noise_seed
    sensor = SensorModel(
        gain=args.gain,
        background=args.background,
        read_noise=args.read_noise,
        electrons_per_dn=args.electrons_per_dn,
        bit_depth=args.bit_depth,
        seed=noise_seed,
    )
    campaign = Campaign(
        n_images=args.images,
        image_size=args.image_size,
        focal_length=args.focal_length,
        pixel_pitch=args.pixel_pitch,
        sun_azimuths_deg=tuple(args.sun_azimuths),
        incidence_deg=args.incidence,
        emission_deg=args.emission,
        look_at=args.look_at,
        range_m=args.range,
        gsd_m=args.gsd,
        fill_fraction=args.fill,
        interval_s=args.interval,
        spin_period_s=args.spin_period,
        pole_ra_dec_deg=args.pole,
        photometric_model=args.photometry,
        sensor=sensor,
    )
    check_body_options(args.kind, args.size, args.resolution)
    res = args.resolution
    if res is not None and args.kind != "terrain":
        res = int(res)
    with output_file(args.out, overwrite=args.overwrite) as tmp:  # checked and locked before the work
        if tmp.suffix.lower() not in SCENE_SUFFIXES:
            raise SpcwarpError(f"{args.out}: scene files must end in {', '.join(SCENE_SUFFIXES)} (--out)")
        scene = make_scene(args.kind, seed=seed, campaign=campaign, size=args.size, resolution=res)
        write_scene(scene, tmp)
    b = scene.body
    print(
        f"{args.out}: {args.kind} seed {seed}, {b.n_vertices} vertices, {b.n_triangles} triangles, "
        f"{len(scene.views)} images of {campaign.image_size[0]}x{campaign.image_size[1]}"
    )
    return 0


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
        print(dumps(d, indent=1))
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
