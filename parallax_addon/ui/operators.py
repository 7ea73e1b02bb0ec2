"""Operators: each calls the scripting API with the material's Parallax settings and nothing more."""

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty

from .. import api
from . import predict, preferences, properties
from .vocabulary import LAYERED, METHOD_ITEMS, PHYSICAL

_NO_MATERIAL = "No active material: select an object that has one"


def _run(operator, call, undo=None, where=None):
    """Run call(); on a ParallaxError run undo(), report the error (prefixed by where(), if given) and
    return {'CANCELLED'} (nothing changed, so no undo step), else {'FINISHED'}."""
    try:
        call()
    except api.ParallaxError as err:
        if undo is not None:
            undo()
        operator.report({"ERROR"}, "{}: {}".format(where(), err) if where is not None else str(err))
        return {"CANCELLED"}
    return {"FINISHED"}


def _material_or_message(cls, context, applied):
    """The active material if it is (applied=True) or is not (False) under parallax, else None with the
    reason set as the poll message."""
    material = properties.active_material(context)
    if material is None:
        cls.poll_message_set(_NO_MATERIAL)
        return None
    if material.library is not None:
        cls.poll_message_set("Material {!r} is linked from a library and cannot be changed".format(material.name))
        return None
    if applied and not api.has_record(material):
        cls.poll_message_set("Material {!r} has no parallax: press Apply first".format(material.name))
        return None
    if not applied and api.has_record(material):
        cls.poll_message_set("Material {!r} already has parallax: use Update or Remove".format(material.name))
        return None
    return material


def _has_height(cls, material):
    if properties.height_of(material) is None and not properties.chain_height(material):
        cls.poll_message_set(
            "Material {!r} has no height source: pick a height image or node group in the Parallax panel".format(
                material.name
            )
        )
        return False
    return True


class PARALLAX_OT_apply(bpy.types.Operator):
    """Insert a parallax node group into the material and route its image textures' UVs through it"""

    bl_idname = "parallax.apply"
    bl_label = "Apply Parallax"
    bl_options = {"REGISTER", "UNDO"}

    target: EnumProperty(
        name="Target",
        items=[
            ("ACTIVE", "Active Material", "The active material"),
            ("SELECTED", "Selected Objects", "Every material of the selected objects that has no parallax yet"),
        ],
        default="ACTIVE",
    )

    @classmethod
    def poll(cls, context):
        material = _material_or_message(cls, context, applied=False)
        return material is not None and _has_height(cls, material)

    def execute(self, context):
        if self.target == "ACTIVE":
            materials = [properties.active_material(context)]
        else:
            materials = [m for m in properties.selected_materials(context) if not api.has_record(m)]
            if not materials:
                self.report({"WARNING"}, "Every material of the selected objects already has parallax")
                return {"CANCELLED"}
        done = []

        def apply_all():
            for material in materials:
                if properties.chain_height(material):  # through ColorRamp, Math...: as batch does
                    api.apply(material, **properties.chain_kwargs(material))
                    properties.adopt_applied(material)
                else:
                    api.apply(material, **properties.api_kwargs(material))
                done.append(material)

        def undo():  # all or nothing: a cancelled operator leaves no undo step
            for applied in done:
                api.remove(applied)

        # The error names the material it came from: the first one not done.
        result = _run(self, apply_all, undo, where=lambda: materials[len(done)].name)
        if result == {"FINISHED"}:
            self.report({"INFO"}, "Parallax applied to {}".format(", ".join(m.name for m in done)))
            unrouted = [t for m in done for t in api.settings(m)["unrouted"]]
            if unrouted:  # inside node groups, which may be shared: not edited, so said
                self.report(
                    {"WARNING"},
                    "These textures inside node groups keep the flat UV: {}; give the group a Vector input "
                    "fed by the Parallax UV".format(", ".join(unrouted)),
                )
        return result


class PARALLAX_OT_from_displacement(bpy.types.Operator):
    """Replace the material's Displacement node by parallax of the same height, space, scale and midlevel"""

    bl_idname = "parallax.from_displacement"
    bl_label = "Parallax from Displacement"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        material = _material_or_message(cls, context, applied=False)
        if material is None:
            return False
        if not api.has_displacement_node(material):
            cls.poll_message_set("Material {!r} has no Displacement node on its Material Output".format(material.name))
            return False
        return True

    def execute(self, context):
        material = properties.active_material(context)

        def apply():
            api.apply(material, **properties.from_displacement_kwargs(material))
            properties.adopt_applied(material)  # the panel now shows what was read from the node

        return _run(self, apply)


class _OnParallax:
    """Base of the operators that change a material's parallax: undoable; poll needs an applied material."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _material_or_message(cls, context, applied=True) is not None


class PARALLAX_OT_update(_OnParallax, bpy.types.Operator):
    """Apply the changed settings in place; only method, layers, units, UV map or height rebuild the group"""

    bl_idname = "parallax.update"
    bl_label = "Update Parallax"

    def execute(self, context):
        material = properties.active_material(context)
        return _run(self, lambda: api.update(material, **properties.api_kwargs(material)))


class PARALLAX_OT_remove(_OnParallax, bpy.types.Operator):
    """Remove the parallax node group and restore the material exactly as it was before Apply"""

    bl_idname = "parallax.remove"
    bl_label = "Remove Parallax"

    def execute(self, context):
        material = properties.active_material(context)
        return _run(self, lambda: api.remove(material))


class PARALLAX_OT_true_displacement(_OnParallax, bpy.types.Operator):
    """Switch the material between parallax and true displacement (Cycles) of the same height, depth and midlevel"""

    bl_idname = "parallax.true_displacement"
    bl_label = "True Displacement"

    enable: BoolProperty(
        name="Enable",
        description="On: a Displacement node moves the surface and the parallax passes its UV through; "
        "off: back to parallax, with every change undone",
        default=True,
    )
    dicing_rate: FloatProperty(
        name="Dicing Rate",
        description="Adaptive subdivision to add to the objects using the material, in pixels per "
        "micropolygon; 0 adds none (the mesh must then be dense enough)",
        default=1.0,
        min=0.0,
        soft_max=8.0,
        subtype="PIXEL",
    )

    @classmethod
    def poll(cls, context):
        if not super().poll(context):
            return False
        material = properties.active_material(context)
        applied = properties.applied_settings(material)
        if applied is None:
            cls.poll_message_set(
                "The parallax node of {!r} was deleted or replaced: press Remove".format(material.name)
            )
            return False
        if applied["units"] not in PHYSICAL:
            cls.poll_message_set("True displacement needs Object or World units: set Units and press Update")
            return False
        return True

    def execute(self, context):
        material = properties.active_material(context)
        rate = self.dicing_rate if self.dicing_rate > 0 else None
        return _run(self, lambda: api.use_true_displacement(material, self.enable, dicing_rate=rate))


class PARALLAX_OT_auto_layers(bpy.types.Operator):
    """Set the fewest layers whose predicted error for the scene's cameras is within the budget, then apply"""

    bl_idname = "parallax.auto_layers"
    bl_label = "Auto Layers"
    bl_options = {"REGISTER", "UNDO"}

    all_cameras: BoolProperty(
        name="All Cameras", description="Use every camera in the scene, not only the active one", default=True
    )

    @classmethod
    def poll(cls, context):
        material = properties.active_material(context)
        if material is None:
            cls.poll_message_set(_NO_MATERIAL)
            return False
        if material.parallax.method not in LAYERED:
            cls.poll_message_set("Auto Layers needs a layered method: Steep, Parallax Occlusion, Relief or Secant")
            return False
        if not isinstance(properties.height_of(material), bpy.types.Image):
            cls.poll_message_set("Auto Layers needs a height image: the error is predicted from its pixels")
            return False
        if context.scene.camera is None:
            cls.poll_message_set("The scene has no camera: the error is predicted for the camera's views")
            return False
        return True

    def execute(self, context):
        material = properties.active_material(context)
        s = material.parallax
        scene = context.scene
        cameras = [o for o in scene.objects if o.type == "CAMERA"] if self.all_cameras else [scene.camera]
        context.view_layer.update()  # current object matrices
        predict.clear_cache()
        layers, result, met = predict.smallest_layers(material, s.error_budget, cameras, scene)
        if layers is None:
            self.report({"ERROR"}, "Auto Layers: {}".format(result.reason))
            return {"CANCELLED"}
        before = (s.layers, s.min_layers, s.max_layers)
        if s.adaptive:
            s.max_layers = layers
            s.min_layers = min(s.min_layers, layers)
        else:
            s.layers = layers

        def restore():  # cancelled: leave the settings as they were
            s.layers, s.min_layers, s.max_layers = before

        call = api.update if api.has_record(material) else api.apply
        if _run(self, lambda: call(material, **properties.api_kwargs(material)), restore) == {"CANCELLED"}:
            return {"CANCELLED"}
        predict.store(material, scene, predict.predict(material, scene=scene))
        level = {"INFO"} if met else {"WARNING"}
        verdict = "within" if met else "still over"
        self.report(
            level, "{} layers: predicted p95 {:.3f} texel, {} {:g}".format(layers, result.p95, verdict, s.error_budget)
        )
        return {"FINISHED"}


class PARALLAX_OT_predict_error(bpy.types.Operator):
    """Predict the UV error of the material's settings as the scene camera sees it; the panel shows the result"""

    bl_idname = "parallax.predict_error"
    bl_label = "Predict Error"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if properties.active_material(context) is None:
            cls.poll_message_set(_NO_MATERIAL)
            return False
        return True

    def execute(self, context):
        material = properties.active_material(context)
        context.view_layer.update()  # current object matrices
        result = predict.predict(material, scene=context.scene)
        predict.store(material, context.scene, result)
        if not result.ok:
            self.report({"WARNING"}, "No error prediction: {}".format(result.reason))
        else:
            text = "Predicted error: mean {:.3g}, p95 {:.3g} texel".format(result.mean, result.p95)
            if result.shadow == result.shadow:  # not NaN: the settings have a shadow
                text += "; shadow {:.1%} off the exact shadow ray".format(result.shadow)
            self.report({"INFO"}, text + ("; {}".format(result.note) if result.note else ""))
        return {"FINISHED"}


class PARALLAX_OT_add_node(bpy.types.Operator):
    """Add a parallax node group with the add-on's default settings, reading the active material's height map"""

    bl_idname = "parallax.add_node"
    bl_label = "Add Parallax Node"
    bl_options = {"REGISTER", "UNDO"}

    method: EnumProperty(name="Method", items=METHOD_ITEMS, default="pom")
    location: FloatVectorProperty(name="Location", size=2, options={"HIDDEN", "SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        space = getattr(context, "space_data", None)
        if space is None or space.type != "NODE_EDITOR" or space.tree_type != "ShaderNodeTree":
            cls.poll_message_set("Only in the Shader Editor")
            return False
        if space.edit_tree is None:
            cls.poll_message_set("The Shader Editor shows no node tree")
            return False
        material = properties.active_material(context)
        if material is None or properties.height_of(material) is None:
            cls.poll_message_set("No height map known: pick a height image in the Parallax panel of the material")
            return False
        return True

    def invoke(self, context, event):
        space = context.space_data
        space.cursor_location_from_region(event.mouse_region_x, event.mouse_region_y)
        self.location = space.cursor_location  # (reading it without a region crashes Blender 4.x)
        result = self.execute(context)
        if "FINISHED" in result:
            bpy.ops.node.translate_attach_remove_on_cancel("INVOKE_DEFAULT")  # move it with the mouse
        return result

    def execute(self, context):
        prefs = preferences.get(context)
        material = properties.active_material(context)
        tree = context.space_data.edit_tree

        def add():
            group = api.build_group(  # refine steps: the method's default (api.DEFAULT_REFINE)
                self.method,
                layers=prefs.layers,
                height=properties.height_of(material),
                scale=prefs.scale,
                units=prefs.units,
            )
            for node in tree.nodes:
                node.select = False
            node = tree.nodes.new("ShaderNodeGroup")
            node.node_tree = group
            node.location = self.location
            node.width = 200
            tree.nodes.active = node

        return _run(self, add)


class PARALLAX_OT_optimize_scene(bpy.types.Operator):
    """Cheapest method and layers within the error budget for every parallax material, camera and frame"""

    bl_idname = "parallax.optimize_scene"
    bl_label = "Optimize for Scene"
    bl_options = {"REGISTER", "UNDO"}

    budget: FloatProperty(
        name="Budget (texels)",
        description="Largest predicted UV error (95th percentile, texels) a material may have",
        default=0.5,
        min=0.01,
        soft_max=4.0,
    )

    @classmethod
    def poll(cls, context):
        if not [o for o in context.scene.objects if o.type == "CAMERA"]:
            cls.poll_message_set("The scene has no camera: the error is predicted for the cameras' views")
            return False
        return True

    def execute(self, context):
        context.view_layer.update()  # current object matrices
        predict.clear_cache()
        reports = []

        def call():
            reports.extend(api.optimize(context.scene, budget_texels=self.budget))

        if _run(self, call, where=lambda: "Optimize for Scene") == {"CANCELLED"}:
            return {"CANCELLED"}
        changed = [r for r in reports if r["changed"]]
        for r in changed:  # the panel shows what is applied now (a material switched flat keeps its group)
            if r["after"] is None:
                continue
            s = bpy.data.materials[r["material"]].parallax
            s.method, s.adaptive = r["after"]["method"], False
            s.layers = r["after"]["layers"] or s.layers  # 0: a single-tap method has none
            s.refine_steps = r["after"]["refine_steps"]
        saved = sum(r["reads_saved"] for r in changed)
        seconds = sum(r.get("seconds_saved", 0.0) for r in changed)
        self.report(
            {"INFO"},
            "Optimize for Scene: {} of {} materials changed, {} height reads per shading point saved, "
            "about {:.2f} s of Cycles CPU time per frame (predicted)".format(
                len(changed), len(reports), saved, seconds
            ),
        )
        return {"FINISHED"}


CLASSES = (
    PARALLAX_OT_apply,
    PARALLAX_OT_from_displacement,
    PARALLAX_OT_update,
    PARALLAX_OT_remove,
    PARALLAX_OT_true_displacement,
    PARALLAX_OT_auto_layers,
    PARALLAX_OT_predict_error,
    PARALLAX_OT_add_node,
    PARALLAX_OT_optimize_scene,
)
