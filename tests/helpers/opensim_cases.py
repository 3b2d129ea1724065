"""Synthetic trials for comparing jaxmbd with OpenSim 4.6 on any model: a sagittal motion (sines
on every in-plane coordinate within its range, couplers applied), ground reactions on the
calcaneus bodies, an ExternalLoads file and an InverseDynamicsTool setup."""

import math
import os

import numpy as np

from jaxmbd.datasets.osim_functions import evaluate
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import read_osim, write_storage
from jaxmbd.datasets.osim import ROTATIONAL

from .paths import OPENSIM_MODELS

MODELS = str(OPENSIM_MODELS)


def synthetic_motion(osim, duration=1.0, rate=100.0):
    """(time (n,), {coordinate: values (n,)}) in rad and m."""
    sag = SagittalModel(osim)
    t = np.linspace(0.0, duration, int(round(duration * rate)) + 1)
    root = sag.bodies[0].joint
    data = {}
    for k, name in enumerate(osim.coordinates):
        c = osim.coordinates[name]
        lo, hi = c.range
        v = np.full_like(t, c.default_value)
        if name in sag.in_plane and c.motion_type == ROTATIONAL:
            centre = 0.5 * (lo + hi) if hi - lo < 2 * math.pi else c.default_value
            v = centre + min(0.35, 0.25 * (hi - lo)) * np.sin(2 * np.pi * t / duration + 0.7 * k)
        elif name in sag.in_plane and c.joint == root:
            v = c.default_value + (0.8 * t if k % 2 else 0.02 * np.sin(4 * np.pi * t / duration))
        data[name] = v
    for coupler in osim.couplers:
        data[coupler.dependent] = coupler.scale * evaluate(coupler.function, data[coupler.independent[0]])
    return t, data


def write_trial(model_path, folder, *, exclude="Muscles", cutoff=-1.0, frame="ground", in_degrees=False):
    """Write motion.mot, grf.mot, loads.xml and setup.xml for `model_path` into `folder`;
    returns the setup path. `frame`: the body the forces are expressed in ("ground" or "foot",
    the calcaneus they act on, converted with jaxmbd's forward kinematics)."""
    osim = read_osim(model_path)
    t, data = synthetic_motion(osim)
    names = list(osim.coordinates)
    table = np.column_stack([data[n] for n in names])
    if in_degrees:
        rot = [k for k, n in enumerate(names) if osim.coordinates[n].motion_type == ROTATIONAL]
        table[:, rot] = np.rad2deg(table[:, rot])
    write_storage(os.path.join(folder, "motion.mot"), t, names, table, title="Coordinates", in_degrees=in_degrees)
    feet = [b for b in osim.bodies if "calcn" in b]
    tg = np.linspace(0.0, 1.0, 1001)
    columns, values, forces = [], [], []
    sag = SagittalModel(osim) if frame != "ground" else None
    for i, body in enumerate(feet):
        prefix = f"{i}_" if i else ""
        force = np.column_stack([80 * np.sin(2 * np.pi * tg), 500 + 150 * np.cos(2 * np.pi * tg + i), 20 * np.sin(6 * tg)])
        point = np.column_stack([0.2 + 0.6 * tg, 0.01 * np.sin(3 * tg), (0.1 if i == 0 else -0.1) + 0 * tg])
        torque = np.column_stack([0 * tg, 2 * np.cos(5 * tg), 5 * np.sin(4 * tg)])
        if sag is not None:  # the same loads expressed in the foot's frame
            motion = np.column_stack([np.interp(tg, t, data[n]) for n in names])
            r, p = sag.kinematics.transforms(motion)[body]
            force, torque = np.einsum("nji,nj->ni", r, force), np.einsum("nji,nj->ni", r, torque)
            point = np.einsum("nji,nj->ni", r, point - p)
        for kind, block in (("ground_force_v", force), ("ground_force_p", point), ("ground_torque_", torque)):
            columns += [f"{prefix}{kind}{a}" for a in "xyz"]
            values.append(block)
        forces.append((f"f{i}", body, prefix, "ground" if sag is None else body))
    write_storage(os.path.join(folder, "grf.mot"), tg, columns, np.column_stack(values), title="grf")
    with open(os.path.join(folder, "loads.xml"), "w") as fh:
        fh.write('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">\n<ExternalLoads name="loads">\n<objects>\n')
        for name, body, prefix, expressed in forces:
            fh.write(f'<ExternalForce name="{name}"><applied_to_body>{body}</applied_to_body>'
                     f"<force_expressed_in_body>{expressed}</force_expressed_in_body><point_expressed_in_body>{expressed}</point_expressed_in_body>"
                     f"<force_identifier>{prefix}ground_force_v</force_identifier><point_identifier>{prefix}ground_force_p</point_identifier>"
                     f"<torque_identifier>{prefix}ground_torque_</torque_identifier></ExternalForce>\n")
        fh.write("</objects>\n<groups />\n<datafile>grf.mot</datafile>\n</ExternalLoads>\n</OpenSimDocument>\n")
    setup = os.path.join(folder, "setup.xml")
    with open(setup, "w") as fh:
        fh.write('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><InverseDynamicsTool name="id">'
                 f"<model_file>{os.path.abspath(model_path)}</model_file><results_directory>{folder}</results_directory>"
                 f"<time_range>0 1</time_range><forces_to_exclude>{exclude}</forces_to_exclude>"
                 "<external_loads_file>loads.xml</external_loads_file><coordinates_file>motion.mot</coordinates_file>"
                 f"<lowpass_cutoff_frequency_for_coordinates>{cutoff}</lowpass_cutoff_frequency_for_coordinates>"
                 "<output_gen_force_file>opensim_id.sto</output_gen_force_file></InverseDynamicsTool></OpenSimDocument>\n")
    return setup


def without_component_forces(model_path, folder):
    """A copy of the model without the force elements among its <components> (OpenSim's ID
    applies those whatever the setup excludes, and jaxmbd does not model them)."""
    import re

    text = open(model_path).read()
    text = re.sub(r"<components>.*?</components>", "<components />", text, count=1, flags=re.S)
    path = os.path.join(folder, os.path.basename(model_path))
    with open(path, "w") as fh:
        fh.write(text)
    return path
