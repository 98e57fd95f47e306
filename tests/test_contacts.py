"""The contact reward's forces (stages/env/contacts.py) in MJX against an analytic answer: a box
of mass M resting on a finger's pad carries M g on that finger's body and nothing on another
finger's, the palm's contacts are never counted, and the table's force (the same decoding of the
constraint rows) is M g where the box rests on the table instead. The reward's error against its
closed form exp(-F / F0), and a reference without the fields it needs refused in one line."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from stages.common.errors import InputError
from stages.env import contacts

MASS, G = 0.1, 9.81

XML = """
<mujoco>
  <option timestep="0.002" gravity="0 0 -9.81" cone="{cone}"/>
  <worldbody>
    <geom name="table" type="box" size="0.3 0.3 0.01" pos="0 0 -0.01"/>
    <body name="palm" pos="0.2 0 0.02">
      <geom type="box" size="0.02 0.02 0.02"/>
      <site name="kp_wrist"/>
      <body name="finger_a" pos="-0.2 0 {pad_z}">
        <geom type="box" size="0.03 0.03 0.005"/>
        <site name="tip_a"/>
      </body>
      <body name="finger_b" pos="-0.2 0.15 0.05">
        <geom type="box" size="0.01 0.01 0.01"/>
        <site name="tip_b"/>
      </body>
    </body>
    <body name="obj" pos="0 0 {obj_z}">
      <freejoint name="object_free"/>
      <geom type="box" size="0.02 0.02 0.01" mass="{mass}"/>
    </body>
  </worldbody>
</mujoco>
"""


def _model(on_pad: bool, cone: str = "pyramidal"):
    # on the pad: the pad's top at z = 0.05, the box rests on it; else the pad is lifted away
    pad_z, obj_z = (0.005, 0.061) if on_pad else (0.3, 0.011)
    return mujoco.MjModel.from_xml_string(XML.format(cone=cone, pad_z=pad_z, obj_z=obj_z, mass=MASS))


def _rest(m, steps=300):
    d = mjx.put_data(m, mujoco.MjData(m))
    mx = mjx.put_model(m)
    step = jax.jit(lambda d: jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mx, x), d))
    return step(d)


def _tables(m, mask=None):
    obj = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("obj").id]
    meta = {"keypoint_sites": ["kp_wrist", "tip_a", "tip_b"]}
    arrays = {"contact_mask": np.ones((4, 3), bool) if mask is None else mask}
    return contacts.keypoint_contacts(m, arrays, meta, obj, m.body("palm").id)


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_box_on_a_pad_weighs_on_that_finger_only(cone):
    m = _model(True, cone)
    kc = _tables(m)
    assert kc.names == ("tip_a", "tip_b")  # the palm's keypoint is never a contacting one
    d = _rest(m)
    f = np.asarray(contacts.keypoint_forces(d, kc, int(m.geom_condim.max()), cone == "elliptic"))
    np.testing.assert_allclose(f[0], MASS * G, rtol=0.02)
    assert abs(f[1]) < 1e-6
    miss = float(contacts.contact_miss(jnp.asarray(f), jnp.asarray([1.0, 0.0]), 0.5))
    np.testing.assert_allclose(miss, np.exp(-f[0] / 0.5), rtol=1e-5)
    both = float(contacts.contact_miss(jnp.asarray(f), jnp.asarray([1.0, 1.0]), 0.5))
    np.testing.assert_allclose(both, (np.exp(-f[0] / 0.5) + 1.0) / 2, rtol=1e-5)
    assert float(contacts.contact_miss(jnp.asarray(f), jnp.zeros(2), 0.5)) == 0.0


def test_box_on_the_table_weighs_on_no_finger_and_on_the_table():
    m = _model(False)
    kc = _tables(m)
    d = _rest(m)
    f = np.asarray(contacts.keypoint_forces(d, kc, 3))
    assert np.all(np.abs(f) < 1e-6)
    g1, g2, fn, active = contacts.contact_normal_forces(d, 3)
    table = m.geom("table").id
    on_table = np.asarray(active & ((g1 == table) | (g2 == table)))
    np.testing.assert_allclose(float(np.sum(np.asarray(fn)[on_table])), MASS * G, rtol=0.02)


def test_keypoints_never_in_contact_are_dropped_and_missing_fields_refused():
    m = _model(True)
    mask = np.zeros((4, 3), bool)
    mask[2, 1] = True
    kc = _tables(m, mask)
    assert kc.names == ("tip_a",) and kc.mask.shape == (4, 1)
    assert _tables(m, np.zeros((4, 3), bool)) is None
    obj = [m.ngeom - 1]
    with pytest.raises(InputError, match="keypoint_sites"):
        contacts.keypoint_contacts(m, {"contact_mask": mask}, {}, obj, 1, source="ref.npz")
    with pytest.raises(InputError, match="contact_mask"):
        contacts.keypoint_contacts(m, {}, {"keypoint_sites": ["tip_a"]}, obj, 1, source="ref.npz")
    with pytest.raises(InputError, match="expected \\(T, 3\\)"):
        contacts.keypoint_contacts(m, {"contact_mask": mask[:, :2]}, {"keypoint_sites": ["kp_wrist", "tip_a", "tip_b"]},
                                   obj, 1)
