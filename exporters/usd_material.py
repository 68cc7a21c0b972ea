"""Fish materials for the USD exporters: a countershaded per-vertex colour and one UsdPreviewSurface per species.

Every fish mesh carries ``primvars:displayColor`` with ``vertex`` interpolation: its own colour (the
AnimationCache's per-fish ``colors``) countershaded, dark on the back and light on the belly, as
pelagic fish are (``cbil_taichi.rigs.shading``, the rule the glTF writer uses too). One material per
species, ``/World/Looks/<species>``, reads that primvar::

    Material <species>
      Shader Surface   UsdPreviewSurface: diffuseColor <- Color.outputs:result (authored value: the
                       species colour, for importers that drop connections), roughness, metallic
      Shader Color     UsdPrimvarReader_float3: varname "displayColor", fallback the species colour

so usdview/Hydra, Houdini (Karma) and Blender show coloured fish straight after import: Blender 5.0
turns the reader into an Attribute node on "displayColor" feeding the Principled BSDF's Base Color
(tests/test_blender_import.py checks it). A per-vertex colour rather than a texture: it needs no UVs
and no texture file beside the shot, and it carries each fish's own tint (a texture would be shared).

No taichi or torch: numpy and pxr only.
"""

from __future__ import annotations

from typing import Sequence

from pxr import Gf, Sdf

from cbil_taichi.rigs.shading import METALLIC, ROUGHNESS, countershade_weights, fish_vertex_colors, rig_vertex_colors

__all__ = ["COLOR_PRIMVAR", "LOOKS_NAME", "countershade_weights", "fish_vertex_colors", "rig_vertex_colors", "define_fish_material",
           "bind_material"]

COLOR_PRIMVAR = "displayColor"
"""The per-vertex colour primvar the material reads (Blender imports it as a colour attribute)."""
LOOKS_NAME = "Looks"
"""Scope under the shot's root prim that holds the materials."""


def define_fish_material(layer: Sdf.Layer, looks: Sdf.Path, name: str, base_color: Sequence[float]) -> Sdf.Path:
    """Author ``<looks>/<name>``: a UsdPreviewSurface whose diffuse colour reads ``primvars:displayColor``.

    ``looks`` must exist in ``layer``; ``base_color`` (linear RGB) is the reader's fallback and the
    surface's authored diffuse colour. Returns the material's path.
    """
    color = Gf.Vec3f(*map(float, base_color))
    material = Sdf.PrimSpec(layer.GetPrimAtPath(looks), name, Sdf.SpecifierDef, "Material")
    surface = Sdf.PrimSpec(material, "Surface", Sdf.SpecifierDef, "Shader")
    reader = Sdf.PrimSpec(material, "Color", Sdf.SpecifierDef, "Shader")

    _uniform(reader, "info:id", Sdf.ValueTypeNames.Token, "UsdPrimvarReader_float3")
    _value(reader, "inputs:varname", Sdf.ValueTypeNames.String, COLOR_PRIMVAR)
    _value(reader, "inputs:fallback", Sdf.ValueTypeNames.Float3, color)
    result = Sdf.AttributeSpec(reader, "outputs:result", Sdf.ValueTypeNames.Float3)

    _uniform(surface, "info:id", Sdf.ValueTypeNames.Token, "UsdPreviewSurface")
    diffuse = _value(surface, "inputs:diffuseColor", Sdf.ValueTypeNames.Color3f, color)
    diffuse.connectionPathList.explicitItems = [result.path]
    _value(surface, "inputs:roughness", Sdf.ValueTypeNames.Float, ROUGHNESS)
    _value(surface, "inputs:metallic", Sdf.ValueTypeNames.Float, METALLIC)
    out = Sdf.AttributeSpec(surface, "outputs:surface", Sdf.ValueTypeNames.Token)

    mat_out = Sdf.AttributeSpec(material, "outputs:surface", Sdf.ValueTypeNames.Token)
    mat_out.connectionPathList.explicitItems = [out.path]
    return material.path


def bind_material(prim: Sdf.PrimSpec, material: Sdf.Path) -> None:
    """Bind ``material`` to ``prim`` (MaterialBindingAPI prepended to whatever schemas it already lists)."""
    schemas = prim.GetInfo("apiSchemas") if prim.HasInfo("apiSchemas") else Sdf.TokenListOp()
    prepended = list(schemas.prependedItems)
    if "MaterialBindingAPI" not in prepended:
        prepended.append("MaterialBindingAPI")
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=prepended))
    rel = Sdf.RelationshipSpec(prim, "material:binding", False)
    rel.targetPathList.explicitItems = [material]


def _value(prim: Sdf.PrimSpec, name: str, type_name, value) -> Sdf.AttributeSpec:
    spec = Sdf.AttributeSpec(prim, name, type_name)
    spec.default = value
    return spec


def _uniform(prim: Sdf.PrimSpec, name: str, type_name, value) -> Sdf.AttributeSpec:
    spec = Sdf.AttributeSpec(prim, name, type_name, Sdf.VariabilityUniform)
    spec.default = value
    return spec
