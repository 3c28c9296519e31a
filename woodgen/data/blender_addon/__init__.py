"""woodgen Aged Log: Add > Mesh > Aged Log, made by woodgen in the background.

Built by ``woodgen blender-addon -o woodgen_blender.zip`` (a Blender 4.2+
extension) from the woodgen it will run. The add-on runs that woodgen as a child
process (:mod:`.runner`: Blender's Python has no woodgen) and imports what it
writes (:mod:`.importer`).

* **Add > Mesh > Aged Log** (``mesh.woodgen_aged_log``): a dialog with woodgen's
  parameters (or a preset TOML, whose values the parameters you change override),
  then woodgen runs in the background: a progress bar in the status bar, Esc
  cancels (woodgen and its workers stop, its folder is removed), errors come back
  as a report with woodgen's one line. The log appears at the 3D cursor.
* **Regenerate** (``object.woodgen_regenerate``, in the log's Object properties
  > woodgen panel): the same dialog with the log's parameters; the new log
  replaces the old one in place (transform, parent and other modifiers kept).
* Preferences: the woodgen to run (an executable, a Python that has woodgen, or a
  Python environment folder; empty: ``woodgen`` on PATH) and the folder logs go to
  (empty: ``//woodgen_logs`` beside a saved .blend file, else the add-on's own
  user folder).

In background mode (``blender -b``, ``import bpy``) the operators run woodgen to
the end before they return: there is no event loop for a timer.
"""

import json
import tomllib
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import importer, runner

BUILD = json.loads((Path(__file__).with_name("woodgen_build.json")).read_text())
#: Jobs running now: [(operator, job)], for the status bar.
RUNNING = []
_live_species = []  # from the woodgen found, once it was asked
_species_items = []  # Blender needs the enum's strings kept alive


def _prefs(context=None):
    context = context or bpy.context
    addon = context.preferences.addons.get(__package__)
    return addon.preferences if addon else None


def woodgen_command(context=None) -> list:
    """The checked woodgen command of the preferences; RunnerError if none fits."""
    prefs = _prefs(context)
    cmd = runner.command_for(prefs.woodgen_path if prefs else "")
    runner.check(cmd, BUILD["woodgen_version"])
    if not _live_species:
        try:
            _live_species[:] = runner.species_of(cmd)
        except runner.RunnerError:
            pass
    return cmd


def species_items(self, context):
    rows = _live_species or BUILD["species"]
    _species_items[:] = [(r["key"], r["key"].replace("_", " "), r.get("latin", "")) for r in rows]
    return _species_items


def output_root(context) -> Path:
    prefs = _prefs(context)
    if prefs and prefs.output_dir:
        return Path(bpy.path.abspath(prefs.output_dir))
    if bpy.data.filepath:
        return Path(bpy.path.abspath("//woodgen_logs"))
    return Path(bpy.utils.extension_path_user(__package__, path="logs", create=True))


class LogParameters:
    """The parameters of ``woodgen generate`` the dialog shows (SI units)."""

    preset: StringProperty(name="Preset", subtype="FILE_PATH", default="",
                           description="a woodgen TOML preset; the parameters you change override it")
    species: EnumProperty(name="Species", items=species_items, description="wood species (woodgen species)")
    diameter: FloatProperty(name="Diameter", default=0.3, min=0.02, max=3.0, unit="LENGTH",
                            description="log diameter")
    length: FloatProperty(name="Length", default=1.0, min=0.05, max=20.0, unit="LENGTH",
                          description="log length")
    years: FloatProperty(name="Years", default=5.0, min=0.0, max=100.0,
                         description="years outdoors since felling")
    sections: IntProperty(name="Sections", default=24, min=1, max=1000,
                          description="time steps of the simulation (one texture set each)")
    nodes: IntProperty(name="Detail (nodes)", default=10000, min=2000, max=1_000_000,
                       description="lattice node budget of the cross-section")
    seed: IntProperty(name="Seed", default=1, min=0)
    schedule: EnumProperty(name="Schedule", default="moisture",
                           items=[("moisture", "Moisture", "drying driven by moisture (default)"),
                                  ("thesis", "Thesis", "the thesis's schedule")])
    climate: EnumProperty(name="Climate", default="temperate",
                          items=[(c, c.title(), "") for c in ("temperate", "humid", "dry", "constant")])
    frames_per_section: IntProperty(name="Frames per Section", default=12, min=1, max=240,
                                    description="playback frames each Section is shown (24 fps)")
    animated: EnumProperty(name="Age", default="ANIMATED",
                           items=[("ANIMATED", "Animated", "the log ages over the frame range"),
                                  ("STATIC", "Static", "one age")])
    age: FloatProperty(name="Static age", default=5.0, min=0.0, max=100.0,
                       description="years, for a static log (the nearest Section)")
    lods: IntProperty(name="LODs", default=1, min=1, max=4,
                      description="levels of detail: 1 full only; up to 4 (1/4, 1/16, a few hundred triangles)")
    texture_size: EnumProperty(name="Texture size", default="1024",
                               items=[(str(2 ** k), f"{2 ** k} px", "") for k in range(6, 13)])
    fast: BoolProperty(name="Fast", default=False,
                       description="look development: at most 3,000 nodes, 6 Sections, 512 px "
                                   "(the values you change still win)")
    # natural form: the stem's log and its ends
    stem_position: EnumProperty(name="Stem position", default="middle",
                                items=[("butt", "Butt", "the lowest log: flares at its butt end"),
                                       ("middle", "Middle", "a middle log (default)"),
                                       ("top", "Top", "the top log: tapers most")])
    end_angle: FloatProperty(name="End cut angle", default=0.0, min=0.0, max=15.0,
                             description="degrees off square of each end cut")
    end_marks: EnumProperty(name="Saw marks", default="circular",
                            items=[("circular", "Circular saw", "arcs of a circular saw on the end faces"),
                                   ("chainsaw", "Chainsaw", "grooves of a chainsaw"),
                                   ("none", "None", "smooth end faces")])
    bark: EnumProperty(name="Bark", default="auto",
                       items=[("auto", "Species' default", "the species' choice: bark on every bundled species "
                                                           "(default)"),
                              ("on", "On", "bark on the side, loosening and falling with age"),
                              ("off", "Off", "a debarked log, wood only"),
                              ("peeled", "Peeled", "a debarked log (as off)")])
    # the species' figures unless switched on (woodgen takes the species' value when unset)
    use_taper: BoolProperty(name="Taper", default=False, description="set the taper instead of the species'")
    taper: FloatProperty(name="Taper", default=0.01, min=0.0, max=0.05,
                         description="diameter loss, m per m of length")
    use_ovality: BoolProperty(name="Ovality", default=False, description="set the ovality instead of the species'")
    ovality: FloatProperty(name="Ovality", default=1.05, min=1.0, max=1.3,
                           description="largest / smallest diameter")
    use_sweep: BoolProperty(name="Sweep", default=False, description="set the sweep instead of the species'")
    sweep: FloatProperty(name="Sweep", default=0.005, min=0.0, max=0.03,
                         description="bow: largest offset of the axis, m per m of length")
    use_pith_offset: BoolProperty(name="Pith offset", default=False,
                                  description="set the pith offset instead of the species'")
    pith_offset: FloatProperty(name="Pith offset", default=0.1, min=0.0, max=0.3,
                               description="pith off the centre, fraction of the radius (wider rings opposite)")
    use_reaction_wood: BoolProperty(name="Reaction wood", default=False,
                                    description="set the reaction wood instead of the species'")
    reaction_wood: FloatProperty(name="Reaction wood", default=0.5, min=0.0, max=1.0,
                                 description="reaction wood on the wide side, 0 (none) to 1")
    use_ring_lobes: BoolProperty(name="Ring lobes", default=False,
                                 description="set the rings' lobes instead of the species'")
    ring_lobes: FloatProperty(name="Ring lobes", default=0.02, min=0.0, max=0.08,
                              description="lobes of the rings at the bark, fraction of the radius")

    FLAGS = {"species": "--species", "diameter": "--diameter", "length": "--length", "years": "--years",
             "sections": "--sections", "nodes": "--nodes", "seed": "--seed", "schedule": "--schedule",
             "climate": "--climate", "frames_per_section": "--frames-per-section", "lods": "--lods",
             "texture_size": "--texture-size", "stem_position": "--stem-position",
             "end_angle": "--end-angle", "end_marks": "--end-marks", "bark": "--bark"}
    #: Figures passed only when their use_<name> switch is on (else the species').
    OPTIONAL = {"taper": "--taper", "ovality": "--ovality", "sweep": "--sweep",
                "pith_offset": "--pith-offset", "reaction_wood": "--reaction-wood",
                "ring_lobes": "--ring-lobes"}

    def params(self, spec: dict) -> dict:
        """The log's parameters for Regenerate: the values woodgen resolved
        (``spec``: the preset, --fast and the dialog's values together), the preset
        (for what the dialog does not show) and the age mode."""
        values = {n: spec[n] for n in self.FLAGS}
        values["texture_size"] = str(values["texture_size"])
        values["lods"] = int(values["lods"] or 1)
        values |= {"preset": self.preset, "animated": self.animated, "age": self.age, "fast": False}
        for n in self.OPTIONAL:  # set in the spec: the switch on with that value
            values[f"use_{n}"] = spec.get(n) is not None
            if spec.get(n) is not None:
                values[n] = spec[n]
        return {"values": values}

    def arguments(self) -> list:
        """generate's flags: with a preset or --fast, only the values set here
        override it; otherwise every value."""
        args = []
        only_set = bool(self.preset) or self.fast
        if self.preset:
            path = Path(bpy.path.abspath(self.preset))
            try:
                tomllib.loads(path.read_text())
            except OSError as exc:
                raise runner.RunnerError(f"cannot read preset {path}: {exc.strerror or exc}") from None
            except tomllib.TOMLDecodeError as exc:
                raise runner.RunnerError(f"preset {path} is not TOML: {exc}") from None
            args.append(str(path))
        if self.fast:
            args.append("--fast")
        for name, flag in self.FLAGS.items():
            if only_set and not self.properties.is_property_set(name):
                continue
            value = getattr(self, name)
            # Blender keeps floats in single precision: 7 digits give the value typed (0.3, not 0.30000001)
            args += [flag, f"{value:.7g}" if isinstance(value, float) else str(value)]
        for name, flag in self.OPTIONAL.items():
            if getattr(self, f"use_{name}"):
                args += [flag, f"{getattr(self, name):.7g}"]
        if self.animated == "STATIC":
            args += ["--age", f"{self.age:.7g}"]
        args += ["--up-axis", "Z", "--meters-per-unit", "1"]
        return args

    def draw_parameters(self, layout):
        layout.use_property_split = True
        layout.prop(self, "preset")
        col = layout.column(align=True)
        for name in ("species", "diameter", "length", "years"):
            col.prop(self, name)
        col = layout.column(align=True)
        for name in ("sections", "nodes", "seed", "schedule", "climate"):
            col.prop(self, name)
        col = layout.column(align=True)
        col.prop(self, "animated", expand=True)
        if self.animated == "STATIC":
            col.prop(self, "age")
        else:
            col.prop(self, "frames_per_section")
        col = layout.column(align=True)
        col.prop(self, "lods")
        col.prop(self, "texture_size")
        col.prop(self, "fast")
        col = layout.column(align=True, heading="Form")
        for name in ("stem_position", "end_angle", "end_marks", "bark"):
            col.prop(self, name)
        for name in self.OPTIONAL:
            row = col.row(align=True)
            row.prop(self, f"use_{name}", text="")
            sub = row.row(align=True)
            sub.active = getattr(self, f"use_{name}")
            sub.prop(self, name)


class _Runs:
    """What the two operators share: start woodgen, follow it, import the result."""

    _job = None
    _timer = None

    def start(self, context):
        try:
            cmd = woodgen_command(context)
            args = self.arguments()
            name = self.folder_name()
            self._job = runner.Job(cmd, args, output_root(context), name=name)
        except (runner.RunnerError, OSError) as exc:
            self.report({"ERROR"}, f"woodgen: {exc}")
            return False
        return True

    def open_dialog(self, context):
        """The parameters' dialog, once a woodgen that fits is found (it says at
        once when none does, and lists its species)."""
        try:
            woodgen_command(context)
        except runner.RunnerError as exc:
            self.report({"ERROR"}, f"woodgen: {exc}")
            return {"CANCELLED"}
        return context.window_manager.invoke_props_dialog(self, width=380)

    def draw(self, context):
        self.draw_parameters(self.layout)

    def folder_name(self) -> str:
        species = self.species if not self.preset else Path(self.preset).stem
        return f"{species}_{self.seed}"

    def run_blocking(self, context):
        if not self.start(context):
            return {"CANCELLED"}
        self._job.wait()
        return self.finish(context)

    def run_modal(self, context):
        if bpy.app.background:
            return self.run_blocking(context)
        if not self.start(context):
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        RUNNING.append(self)
        _redraw_status(context)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            self._stop(context)
            self.report({"WARNING"}, "woodgen: cancelled (nothing was kept)")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        state = self._job.poll()
        _redraw_status(context)
        if state == "running":
            return {"PASS_THROUGH"}
        self._stop(context)
        return self.finish(context)

    def cancel(self, context):  # Blender quits or the window closes
        if self._job is not None:
            self._job.cancel()
        self._stop(context)

    def _stop(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self in RUNNING:
            RUNNING.remove(self)
        _redraw_status(context)

    def finish(self, context):
        job = self._job
        if job.state != "done":
            if job.state == "failed":
                self.report({"ERROR"}, f"woodgen: {job.error}")
            return {"CANCELLED"}
        try:
            job.summary["woodgen_version"] = BUILD["woodgen_version"]
            self._params = self.params(job.summary["spec"])
            obj = self.place(context, job)
        except RuntimeError as exc:
            import shutil

            shutil.rmtree(job.folder, ignore_errors=True)
            self.report({"ERROR"}, f"woodgen: {exc}")
            return {"CANCELLED"}
        a = job.summary["asset"]
        when = f"{a['age_years']:.3g} years" if a["static"] else f"{a['sections']} Sections"
        self.report({"INFO"}, f"woodgen: {obj.name}, {job.summary['spec']['species']}, {when} "
                              f"({job.folder})")
        return {"FINISHED"}


class WOODGEN_OT_aged_log(_Runs, LogParameters, bpy.types.Operator):
    """Add an aged log made by woodgen (runs in the background; Esc cancels)"""

    bl_idname = "mesh.woodgen_aged_log"
    bl_label = "Aged Log"
    bl_options = {"UNDO"}

    def invoke(self, context, event):
        return self.open_dialog(context)

    def execute(self, context):
        return self.run_modal(context)

    def place(self, context, job):
        obj = importer.import_log(context, job.usd, job.summary, self._params)
        obj.location = context.scene.cursor.location
        for o in context.selected_objects:
            o.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        return obj


class WOODGEN_OT_regenerate(_Runs, LogParameters, bpy.types.Operator):
    """Rerun woodgen for the selected log with changed parameters and replace it in
    place (its transform, parent and modifiers are kept)"""

    bl_idname = "object.woodgen_regenerate"
    bl_label = "Regenerate Aged Log"
    bl_options = {"UNDO"}

    target: StringProperty(name="Object", default="", options={"HIDDEN"},
                           description="the log to replace (default: the active object)")

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and "woodgen_params" in obj

    def _target(self, context):
        return bpy.data.objects.get(self.target) if self.target else context.active_object

    def invoke(self, context, event):
        obj = self._target(context)
        stored = json.loads(obj.get("woodgen_params", "{}"))
        changed = {n for n in stored.get("values", {}) if self.properties.is_property_set(n)}
        for name, value in stored.get("values", {}).items():
            if name not in changed:
                try:
                    setattr(self, name, value)
                except (TypeError, ValueError):
                    pass
        return self.open_dialog(context)

    def execute(self, context):
        obj = self._target(context)
        if obj is None or "woodgen_params" not in obj:
            self.report({"ERROR"}, "woodgen: select a log made by the add-on")
            return {"CANCELLED"}
        # values not given here are the log's own (a script calling the operator)
        stored = json.loads(obj.get("woodgen_params", "{}"))
        for name, value in stored.get("values", {}).items():
            if not self.properties.is_property_set(name):
                try:
                    setattr(self, name, value)
                except (TypeError, ValueError):
                    pass
        self.target = obj.name
        return self.run_modal(context)

    def place(self, context, job):
        old = bpy.data.objects.get(self.target)
        if old is None:
            raise RuntimeError(f"the log {self.target} is gone")
        new = importer.import_log(context, job.usd, job.summary, self._params, name=old.name + " new")
        importer.replace_in_place(old, new)
        for o in context.selected_objects:
            o.select_set(False)
        old.select_set(True)  # the import selected its own objects; the log is the active one again
        context.view_layer.objects.active = old
        return old


class WOODGEN_PT_object(bpy.types.Panel):
    bl_label = "woodgen"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "object"

    @classmethod
    def poll(cls, context):
        return context.object is not None and "woodgen_spec" in context.object

    def draw(self, context):
        obj = context.object
        layout = self.layout
        layout.use_property_split = True
        paths = json.loads(obj.get("woodgen_lod_paths", "[]"))
        if len(paths) > 1:
            layout.prop(obj, "woodgen_lod", text=f"LOD (0-{len(paths) - 1})")
        col = layout.column(align=True)
        col.label(text=f"{obj['woodgen_species']}, seed {obj['woodgen_seed']}")
        rng = importer.frame_range(obj)
        if rng is None:
            col.label(text=f"static, {obj['woodgen_age_years']:.3g} years")
        else:
            col.label(text=f"{obj['woodgen_years']:g} years over frames {rng[0]}-{rng[1]}")
        layout.operator(WOODGEN_OT_regenerate.bl_idname, text="Regenerate", icon="FILE_REFRESH")


class WOODGEN_OT_check(bpy.types.Operator):
    """Find the woodgen of the preferences and check its version"""

    bl_idname = "preferences.woodgen_check"
    bl_label = "Check woodgen"

    def execute(self, context):
        try:
            cmd = runner.command_for(_prefs(context).woodgen_path)
            version = runner.check(cmd, BUILD["woodgen_version"])
        except runner.RunnerError as exc:
            self.report({"ERROR"}, f"woodgen: {exc}")
            return {"CANCELLED"}
        _live_species.clear()
        self.report({"INFO"}, f"woodgen {version}: {' '.join(cmd)}")
        return {"FINISHED"}


class WOODGEN_Preferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    woodgen_path: StringProperty(
        name="woodgen", subtype="FILE_PATH", default="",
        description="a woodgen executable, a Python that has woodgen, or a Python environment folder; "
                    "empty: woodgen on PATH")
    output_dir: StringProperty(
        name="Logs folder", subtype="DIR_PATH", default="",
        description="where the logs' files go; empty: //woodgen_logs beside the .blend file, "
                    "or the add-on's user folder for an unsaved file")

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "woodgen_path")
        layout.prop(self, "output_dir")
        layout.label(text=f"This add-on was built for woodgen {BUILD['woodgen_version']}.")
        layout.operator(WOODGEN_OT_check.bl_idname)


def _lod_changed(self, context):
    importer.apply_lod(self)


def _draw_menu(self, context):
    self.layout.operator(WOODGEN_OT_aged_log.bl_idname, text="Aged Log", icon="MESH_CYLINDER")


def _draw_status(self, context):
    for op in RUNNING:
        job = op._job
        row = self.layout.row(align=True)
        row.progress(factor=job.progress, type="BAR",
                     text=f"woodgen: {job.stage} {job.progress * 100:.0f} % (Esc cancels)")


def _redraw_status(context):
    screen = getattr(context, "screen", None)
    for area in (screen.areas if screen else []):
        if area.type == "STATUSBAR":
            area.tag_redraw()


CLASSES = (WOODGEN_Preferences, WOODGEN_OT_check, WOODGEN_OT_aged_log, WOODGEN_OT_regenerate,
           WOODGEN_PT_object)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.woodgen_lod = IntProperty(
        name="LOD", default=0, min=0, max=3, update=_lod_changed,
        description="level of detail shown: 0 full, then 1/4, 1/16, a few hundred triangles")
    bpy.types.VIEW3D_MT_mesh_add.append(_draw_menu)
    bpy.types.STATUSBAR_HT_header.append(_draw_status)


def unregister():
    for op in list(RUNNING):
        op._job.cancel()
    RUNNING.clear()
    bpy.types.STATUSBAR_HT_header.remove(_draw_status)
    bpy.types.VIEW3D_MT_mesh_add.remove(_draw_menu)
    del bpy.types.Object.woodgen_lod
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
