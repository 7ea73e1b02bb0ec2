"""What the UI tests share: a textured material, context overrides and a recording stand-in for
UILayout that checks every call against Blender's own signatures (fixtures: conftest.py)."""

import math

import bpy
import numpy as np


def height_values(n=64):
    yy, xx = np.mgrid[0:n, 0:n] / n
    return (0.5 + 0.4 * np.sin(xx * 2 * math.pi * 3) * np.cos(yy * 2 * math.pi * 2)).astype(np.float32)


def textured_material(name="Bricks", image=None):
    """A Principled material whose base colour is an Image Texture reading `image` with no vector link."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    tree = mat.node_tree
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tree.links.new(tex.outputs["Color"], tree.nodes["Principled BSDF"].inputs["Base Color"])
    return mat


def override(s, **extra):
    ctx = {"object": s["obj"], "active_object": s["obj"], "selected_objects": [s["obj"]], "material": s["mat"]}
    ctx.update(extra)
    return bpy.context.temp_override(**ctx)


# --------------------------------------------------------------------------------------------------
# A recording stand-in for UILayout


class Recorder:
    """Records prop / prop_search / operator / label calls of a draw(); sub-layouts share the log."""

    def __init__(self, log=None):
        object.__setattr__(self, "log", [] if log is None else log)

    def __setattr__(self, name, value):
        assert name in bpy.types.UILayout.bl_rna.properties, f"layout has no attribute {name!r}"

    def _child(self, *args, **kwargs):
        return Recorder(self.log)

    column = row = box = split = column_flow = grid_flow = _child

    def prop(self, data, name, **kwargs):
        self._check("prop", kwargs)
        self.log.append(("prop", data, name))
        if "text" in kwargs:
            self.log.append(("text", name, kwargs["text"]))

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        self._check("prop_search", kwargs)
        self.log.append(("prop", data, name))
        self.log.append(("search", search_data, search_name))

    def operator(self, idname, **kwargs):
        self._check("operator", kwargs)
        module, name = idname.split(".")
        assert getattr(bpy.types, f"{module.upper()}_OT_{name}", None) is not None, f"no operator {idname}"
        props = OperatorProps(getattr(getattr(bpy.ops, module), name).get_rna_type(), kwargs)
        self.log.append(("operator", idname, props))
        return props

    def label(self, text="", **kwargs):
        self._check("label", kwargs)
        self.log.append(("label", text, None))

    def separator(self, **kwargs):
        pass

    def menu(self, idname, **kwargs):
        self._check("menu", kwargs)
        assert getattr(bpy.types, idname, None) is not None, f"no menu {idname}"
        self.log.append(("menu", idname, None))

    @staticmethod
    def _check(function, kwargs):
        """Every keyword is a parameter of that UILayout function, every icon a real one."""
        parameters = bpy.types.UILayout.bl_rna.functions[function].parameters
        for key in kwargs:
            assert key in parameters, f"UILayout.{function} has no parameter {key!r}"
        if "icon" in kwargs:
            icons = parameters["icon"].enum_items.keys()
            assert kwargs["icon"] in icons, f"unknown icon {kwargs['icon']!r}"

    def props(self):
        return [(data, name) for kind, data, name in self.log if kind == "prop"]

    def names(self, kind):
        return [data if kind != "prop" else name for k, data, name in self.log if k == kind]

    def texts(self):
        """{property name: the text= it was drawn with}."""
        return {name: text for kind, name, text in self.log if kind == "text"}

    def operators(self, idname):
        """The OperatorProps of every button for `idname`, in drawing order."""
        return [props for kind, name, props in self.log if kind == "operator" and name == idname]


class OperatorProps:
    """The properties a draw() sets on an operator button, checked against the operator's own."""

    def __init__(self, rna, layout_kwargs):
        object.__setattr__(self, "rna", rna)
        object.__setattr__(self, "layout_kwargs", layout_kwargs)
        object.__setattr__(self, "values", {})

    def __setattr__(self, name, value):
        assert name in self.rna.properties, f"operator {self.rna.identifier} has no property {name!r}"
        self.values[name] = value


class FakePanel:
    def __init__(self, panel_cls):
        self.layout = Recorder()
        self.material_of = panel_cls.material_of


def draw(panel_cls, context):
    fake = FakePanel(panel_cls)
    panel_cls.draw(fake, context)
    return fake.layout


def assert_bound(layout):
    for data, name in layout.props():
        assert data.bl_rna.properties.get(name) is not None, f"{type(data).__name__} has no property {name!r}"
    for kind, data, name in layout.log:
        if kind == "search":
            assert data.bl_rna.properties.get(name) is not None
