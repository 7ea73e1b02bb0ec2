"""UI tests: the add-on is registered once per test module (and unregistered after it), and `scene`
gives a plane with a textured material, its height image and a camera 35 degrees above it."""

import pytest
from ui_support import height_values, textured_material

import parallax_addon
from parallax_addon import scenes


@pytest.fixture(scope="module", autouse=True)
def addon():
    parallax_addon.register()
    yield
    parallax_addon.unregister()


@pytest.fixture
def scene(fresh):
    """A plane with a textured material, its height image and a camera 35 degrees above it."""
    obj = scenes.plane()
    image = scenes.float_image("tiles_height", height_values())
    mat = textured_material("Tiles", image)
    obj.data.materials.append(mat)
    cam = scenes.camera(elevation=35.0)
    return {"obj": obj, "mat": mat, "image": image, "cam": cam, "scene": fresh}
