"""woodgen's Blender side of ``woodgen render``: one contact sheet from a job file.

Run by :func:`woodgen.tools.render.render_sheet` in a Python that has ``bpy`` (Blender as
a module, which pins its own numpy, so it lives in a venv of its own)::

    python render_blender.py JOB.json

The job (JSON) names the assets (each with its ``kind``, ``usd`` or ``gltf``, which
woodgen's format registry decides: no list of extensions is kept here), the frames,
the views, the Cycles samples, the tile size, the seed and the PNG to write. Each asset is imported with Blender's own
importers, lit by a sun and a grey world over a ground plane, framed once per view
and rendered with Cycles on the CPU. The captioned tiles go into ONE png whose
``woodgen:layout`` text chunk records every tile's box, asset, frame, age and view.

Errors about the job print one line ``error: ...`` on stderr and exit 2; anything
else exits 1 with the exception on one line. Blender's own chatter goes to
``blender.log`` in the job's folder.

This file runs only under the bpy Python: it must not import woodgen.
"""

import json
import math
import os
import sys
import time
import traceback
from pathlib import Path

#: The asset kinds the job may name, and so the formats this script imports.
KINDS = ("usd", "gltf")
LABEL_ATTRS = ("surfaceLabel", "_LABEL")  # 0 side, 1 end grain, 2 crack


class JobError(Exception):
    """A problem with the job or its assets: one line, exit 2."""


def to_log(log):
    """Point fds 1 and 2 at ``log``: Blender and Cycles print from C (GPU libraries
    not found, import timings, render progress). Our own lines keep going to the
    caller through ``sys.stdout``/``sys.stderr``, which stay on the original streams."""
    sys.stdout.flush()
    sys.stderr.flush()
    out = os.fdopen(os.dup(1), "w", buffering=1)
    err = os.fdopen(os.dup(2), "w", buffering=1)
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    sys.stdout, sys.stderr = out, err


if __name__ == "__main__" and len(sys.argv) == 2:
    try:
        to_log(Path(json.loads(Path(sys.argv[1]).read_text())["work"]) / "blender.log")
    except (OSError, ValueError, KeyError, TypeError):
        pass  # main() reports the bad job

try:
    import bpy
    import numpy as np
    from mathutils import Vector
except ImportError as exc:  # reported by the caller as one line
    print(f"error: {sys.executable} cannot import {exc.name or 'bpy'}", file=sys.stderr)
    sys.exit(2)
try:
    from PIL import Image, ImageDraw, ImageFont, PngImagePlugin
except ImportError:
    print(f"error: {sys.executable} has bpy but not pillow (pip install pillow)", file=sys.stderr)
    sys.exit(2)


# --- import ---------------------------------------------------------------------


class Imported:
    """One asset in the scene: its meshes, frame range and how to caption a frame."""

    def __init__(self, path, info):
        self.path = path
        self.info = info
        self.kind = info.get("kind")
        if self.kind not in KINDS:
            raise JobError(f"{path}: unknown asset kind {self.kind!r} (known: {', '.join(KINDS)})")
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if self.kind == "usd":
            result = bpy.ops.wm.usd_import(filepath=str(path), set_frame_range=True)
        else:
            result = bpy.ops.import_scene.gltf(filepath=str(path))
        if "FINISHED" not in result:
            raise JobError(f"{path}: Blender could not import it")
        scene = bpy.context.scene
        self.meshes = [o for o in scene.objects if o.type == "MESH"]
        if not self.meshes:
            raise JobError(f"{path}: no mesh in it")
        self.fps = scene.render.fps / scene.render.fps_base
        if self.kind == "usd":
            # The importer maps time code t to frame t and sets the scene range from
            # the stage; a Mesh Sequence Cache modifier reads the samples per frame.
            animated = any(m.type == "MESH_SEQUENCE_CACHE" for o in self.meshes for m in o.modifiers)
            self.start, self.end = scene.frame_start, scene.frame_end
        else:
            # glTF animations become actions in frames (seconds x scene fps).
            ranges = [a.frame_range for a in bpy.data.actions]
            animated = bool(ranges)
            if animated:
                self.start = math.floor(min(r[0] for r in ranges))
                self.end = math.ceil(max(r[1] for r in ranges))
                scene.frame_start, scene.frame_end = self.start, self.end
        if not animated:
            self.start = self.end = scene.frame_current
        self.animated = animated
        self.labels = next((n for n in LABEL_ATTRS
                            if all(n in o.data.attributes for o in self.meshes)), "")

    def frames(self, wanted):
        """``first``/``mid``/``last``/integers -> distinct frames in range, in order."""
        named = {"first": self.start, "mid": (self.start + self.end) // 2, "last": self.end}
        out = []
        for tok in wanted:
            f = named[tok] if tok in named else int(tok)
            f = min(max(f, self.start), self.end)
            if f not in out:
                out.append(f)
        return out

    def age(self, frame):
        """The log's age in years at ``frame`` (None when the asset does not say)."""
        info = self.info
        if info.get("usd_ages"):  # [[time code, years], ...], held between samples
            held = [a for t, a in info["usd_ages"] if t <= frame + 1e-9]
            return held[-1] if held else info["usd_ages"][0][1]
        if info.get("gltf_ages"):
            ages, sps = info["gltf_ages"], info.get("seconds_per_section") or 1.0
            if not self.animated:
                return ages[-1] if len(ages) == 1 else None
            k = int(math.floor(frame / self.fps / sps + 1e-6))
            return ages[min(max(k, 0), len(ages) - 1)]
        return None

    def when(self, frame):
        if not self.animated:
            return "static"
        if self.kind == "usd":
            return f"time code {frame}"
        return f"frame {frame} ({frame / self.fps:.2f} s)"

    def points(self, limit=30000):
        """World-space vertices of what renders at the current frame (N x 3)."""
        dg = bpy.context.evaluated_depsgraph_get()
        chunks = []
        for o in self.meshes:
            ev = o.evaluated_get(dg)
            if ev.hide_render or min(abs(s) for s in ev.matrix_world.to_scale()) < 1e-9:
                continue  # woodgen's glTF hides the other Sections at scale 0
            me = ev.to_mesh()
            co = np.empty(len(me.vertices) * 3)
            me.vertices.foreach_get("co", co)
            ev.to_mesh_clear()
            m = np.array(ev.matrix_world)
            chunks.append(co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])
        pts = np.concatenate(chunks) if chunks else np.zeros((0, 3))
        return pts[:: max(1, len(pts) // limit)]


# --- stage ----------------------------------------------------------------------


def principled(name, rgb, roughness):
    mat = bpy.data.materials.new(name)
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = roughness
    return mat


def label_material(attr):
    """Emission pure red / green / blue for label 0 side / 1 end grain / 2 crack."""
    mat = bpy.data.materials.new("woodgen_labels")
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    emit = nt.nodes.new("ShaderNodeEmission")
    read = nt.nodes.new("ShaderNodeAttribute")
    read.attribute_name = attr
    rgb = nt.nodes.new("ShaderNodeCombineColor")
    for i, channel in enumerate(("Red", "Green", "Blue")):
        eq = nt.nodes.new("ShaderNodeMath")
        eq.operation = "COMPARE"
        eq.inputs[1].default_value = float(i)
        eq.inputs[2].default_value = 0.5
        nt.links.new(read.outputs["Fac"], eq.inputs[0])
        nt.links.new(eq.outputs[0], rgb.inputs[channel])
    nt.links.new(rgb.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs["Emission"], out.inputs["Surface"])
    return mat


class Stage:
    """Render settings, world, ground, sun and camera for the imported asset."""

    def __init__(self, job):
        scene = bpy.context.scene
        self.scene = scene
        r = scene.render
        r.engine = "CYCLES"
        r.resolution_x, r.resolution_y = job["res"]
        r.resolution_percentage = 100
        r.image_settings.file_format = "PNG"
        r.image_settings.color_mode = "RGB"
        c = scene.cycles
        c.device = "CPU"
        c.samples = job["samples"]
        c.seed = job["seed"]
        c.use_animated_seed = False
        c.max_bounces = 4
        c.use_adaptive_sampling = False  # same noise pattern, whatever the machine
        self.denoiser = ""
        if job.get("denoise", True):
            c.use_denoising = True
            try:
                c.denoiser = "OPENIMAGEDENOISE"
                c.denoising_quality = "BALANCED"
                self.denoiser = "OpenImageDenoise"
            except TypeError:
                self.denoiser = "Blender's default denoiser"
        else:
            c.use_denoising = False
        scene.view_settings.view_transform = "Standard"  # colours as authored

        world = bpy.data.worlds.new("woodgen_grey")
        bg = world.node_tree.nodes["Background"]
        bg.inputs["Color"].default_value = (0.45, 0.47, 0.5, 1.0)
        bg.inputs["Strength"].default_value = 0.7
        self.world = world
        self.black = bpy.data.worlds.new("woodgen_black")
        self.black.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
        scene.world = world

        self.ground = bpy.data.objects.new("woodgen_ground", bpy.data.meshes.new("woodgen_ground"))
        self.ground.data.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
        self.ground.data.materials.append(principled("woodgen_ground", (0.32, 0.32, 0.32), 0.9))
        self.sun = bpy.data.objects.new("woodgen_sun", bpy.data.lights.new("woodgen_sun", "SUN"))
        self.sun.data.energy = 2.8
        self.sun.data.angle = math.radians(4)
        self.cam = bpy.data.objects.new("woodgen_camera", bpy.data.cameras.new("woodgen_camera"))
        self.cam.data.lens = 50
        self.cam.data.sensor_fit = "HORIZONTAL"
        for ob in (self.ground, self.sun, self.cam):
            scene.collection.objects.link(ob)
        scene.camera = self.cam

    def frame(self, view, pts):
        """Place ground, sun and camera around the log (its vertices ``pts``)."""
        lo, hi = pts.min(0), pts.max(0)
        size = hi - lo
        axis = int(np.argmax(size))  # the log lies along its longest extent
        a = Vector((0.0, 0.0, 0.0))
        a[axis] = 1.0
        z = Vector((0.0, 0.0, 1.0))
        if axis == 2:  # a standing log: look at it from -Y, "above" is +X
            side, up = Vector((0.0, -1.0, 0.0)), Vector((1.0, 0.0, 0.0))
        else:          # a lying log: its side faces a x z, above is +Z
            side, up = a.cross(z), z
        diameter = max(size[i] for i in range(3) if i != axis)
        length = size[axis]
        self.ground.location = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - 1e-4 * length)
        self.ground.scale = (20 * max(length, diameter),) * 3
        light = (0.55 * a + 0.45 * side + 0.75 * up + 0.25 * z).normalized()
        self.sun.rotation_euler = (-light).to_track_quat("-Z", "Y").to_euler()
        if view == "hero":    # three-quarter: the +axis end face and the side
            d, fit = 0.80 * a + 0.50 * side + 0.38 * up, pts
        elif view == "end":   # onto the +axis end face, a little off the axis
            d = 0.92 * a + 0.22 * side + 0.30 * up
            fit = pts[pts[:, axis] > hi[axis] - 0.25 * diameter]
        else:                 # side: across the axis, a little from above
            d, fit = 0.92 * side + 0.38 * up, pts
        self.aim(d.normalized(), fit)

    def aim(self, d, pts, fill=0.9):
        """Look along -d from the distance at which ``pts`` fill ``fill`` of the frame;
        centre them with lens shift."""
        cam = self.cam
        rot = (-d).to_track_quat("-Z", "Y")
        right = np.array(rot @ Vector((1.0, 0.0, 0.0)))
        cup = np.array(rot @ Vector((0.0, 1.0, 0.0)))
        dv = np.array(d)
        centre = (pts.min(0) + pts.max(0)) / 2
        q = pts - centre
        x, y, depth = q @ right, q @ cup, q @ dv
        r = self.scene.render
        tan_h = cam.data.sensor_width / 2 / cam.data.lens
        tan_v = tan_h * r.resolution_y / r.resolution_x

        def share(dist):  # the part of the frame the points span from distance dist
            return max(np.ptp(x / (dist - depth)) / tan_h, np.ptp(y / (dist - depth)) / tan_v) / 2

        near = depth.max() * 1.001 + 1e-9
        far = near + 100 * float(np.ptp(pts, 0).max()) / tan_h
        for _ in range(48):
            mid = (near + far) / 2
            if share(mid) > fill:
                near = mid
            else:
                far = mid
        u, v = x / (far - depth), y / (far - depth)
        cam.data.shift_x = (u.max() + u.min()) / 2 / (2 * tan_h)
        cam.data.shift_y = (v.max() + v.min()) / 2 / (2 * tan_h)
        cam.location = Vector((centre + dv * far).tolist())
        cam.rotation_euler = rot.to_euler()
        cam.data.clip_start, cam.data.clip_end = far / 100, far * 100

    def render(self, png):
        self.scene.render.filepath = str(png)
        bpy.ops.render.render(write_still=True)

    def render_labels(self, asset, png):
        """The same view with flat label colours, one sample, no denoising, no filter:
        which surface every pixel sees, for measuring the picture."""
        scene, c = self.scene, self.scene.cycles
        keep = (c.samples, c.use_denoising, c.filter_width, scene.world, c.max_bounces)
        mat = bpy.data.materials.get("woodgen_labels") or label_material(asset.labels)
        for o in asset.meshes:
            if not o.material_slots:
                o.data.materials.append(None)
            for slot in o.material_slots:
                slot.link, slot.material = "OBJECT", mat
        self.ground.hide_render = True
        c.samples, c.use_denoising, c.filter_width, scene.world, c.max_bounces = 1, False, 0.01, self.black, 0
        try:
            self.render(png)
        finally:
            c.samples, c.use_denoising, c.filter_width, scene.world, c.max_bounces = keep
            self.ground.hide_render = False
            for o in asset.meshes:
                for slot in o.material_slots:
                    slot.link = "DATA"


# --- sheet ----------------------------------------------------------------------


def font(size, bold=False):
    try:
        return ImageFont.truetype("DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf", size)
    except OSError:
        try:
            return ImageFont.load_default(size)
        except TypeError:  # pillow < 10.1
            return ImageFont.load_default()


def clip(draw, text, fnt, width):
    while text and draw.textlength(text, font=fnt) > width:
        text = text[:-2] + "…"
    return text


def compose(tiles, cols, title, out, meta):
    """tiles: [{"png", "line1", "line2", ...}] in rows of ``cols`` -> one PNG at ``out``."""
    tw, th = Image.open(tiles[0]["png"]).size
    pad, cap = 6, 36
    small = tw < 240
    f_title, f1, f2 = font(13 if small else 15, True), font(11 if small else 13, True), font(11 if small else 12)
    width = cols * (tw + pad) + pad
    lines = [""]  # the title, wrapped at its "  |  " separators
    for part in title.split("  |  "):
        joined = f"{lines[-1]}  |  {part}" if lines[-1] else part
        if f_title.getlength(joined) <= width - 2 * pad or not lines[-1]:
            lines[-1] = joined
        else:
            lines.append(part)
    step = 17 if small else 20
    head = 8 + step * len(lines)
    rows = math.ceil(len(tiles) / cols)
    sheet = Image.new("RGB", (width, head + rows * (th + cap + pad)), (26, 26, 30))
    draw = ImageDraw.Draw(sheet)
    for i, line in enumerate(lines):
        draw.text((pad, 5 + step * i), clip(draw, line, f_title, width - 2 * pad), font=f_title,
                  fill=(240, 240, 240))
    boxes = []
    for i, t in enumerate(tiles):
        r, c = divmod(i, cols)
        x, y = pad + c * (tw + pad), head + r * (th + cap + pad)
        sheet.paste(Image.open(t["png"]).convert("RGB"), (x, y))
        draw.text((x + 2, y + th + 3), clip(draw, t["line1"], f1, tw - 4), font=f1, fill=(235,) * 3)
        draw.text((x + 2, y + th + 19), clip(draw, t["line2"], f2, tw - 4), font=f2, fill=(190,) * 3)
        boxes.append({k: t[k] for k in ("asset", "frame", "age", "view", "mask") if k in t}
                     | {"box": [x, y, tw, th]})
    info = PngImagePlugin.PngInfo()
    info.add_text("woodgen:layout", json.dumps(meta | {"tiles": boxes}))
    sheet.save(out, pnginfo=info)
    return sheet.size


# --- main -----------------------------------------------------------------------


def run(job):
    t0 = time.time()
    work = Path(job["work"])
    masks = Path(job["masks"]) if job.get("masks") else None
    tiles = []
    denoiser = ""
    for n, a in enumerate(job["assets"]):
        path = Path(a["path"])
        asset = Imported(path, a)
        stage = Stage(job)
        denoiser = stage.denoiser
        if masks is not None and not asset.labels:
            print(f"note: {path.name} has no {' or '.join(LABEL_ATTRS)}: no label masks", flush=True)
        for frame in asset.frames(job["frames"]):
            stage.scene.frame_set(frame)
            pts = asset.points()
            if not len(pts):
                raise JobError(f"{path}: nothing to render at frame {frame}")
            for view in job["views"]:
                t1 = time.time()
                stage.frame(view, pts)
                png = work / f"tile_{n}_{frame}_{view}.png"
                stage.render(png)
                tile = {"png": png, "asset": a["label"], "frame": frame, "age": asset.age(frame),
                        "view": view, "line1": a["label"], "line2": f"{view} · {asset.when(frame)}"}
                if tile["age"] is not None:
                    tile["line1"] += f" · age {tile['age']:.3g} y"
                if masks is not None and asset.labels:
                    mask = masks / f"{n:02d}_{Path(a['label']).stem}_f{frame}_{view}.png"
                    stage.render_labels(asset, mask)
                    tile["mask"] = str(mask)
                tiles.append(tile)
                print(f"  {a['label']} frame {frame} {view}: {time.time() - t1:.1f} s", flush=True)
    cols = len(job["views"])
    w, h = job["res"]
    title = (f"{', '.join(a['label'] for a in job['assets'])}  |  Blender {bpy.app.version_string} "
             f"Cycles CPU  |  {job['samples']} spp{', denoised' if denoiser else ''}  |  "
             f"{w}x{h}, seed {job['seed']}")
    meta = {"blender": bpy.app.version_string, "samples": job["samples"], "res": [w, h],
            "seed": job["seed"], "denoiser": denoiser, "cols": cols}
    size = compose(tiles, cols, title, job["out"], meta)
    print(f"sheet {size[0]}x{size[1]}, {len(tiles)} tiles, {time.time() - t0:.1f} s", flush=True)


def main(argv):
    if len(argv) != 1:
        print("error: usage: render_blender.py JOB.json", file=sys.stderr)
        return 2
    job = {}
    try:
        job = json.loads(Path(argv[0]).read_text())
        run(job)
    except JobError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - one line for the caller, the rest in the log
        try:
            with open(Path(job.get("work", ".")) / "blender.log", "a") as fh:
                traceback.print_exc(file=fh)
        except Exception:  # noqa: BLE001
            pass
        msg = str(exc).splitlines()[0] if str(exc) else ""
        print(f"error: Blender failed ({type(exc).__name__}: {msg})", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
