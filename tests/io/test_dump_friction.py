"""`dump_model` writes each contact's friction law's own term only: the bristle's
tangential_stiffness, the others' smoothing velocity; loaded again, every other field is the
same and the unused one takes its default (the foot a tanh contact fit writes no longer carries
its inert start value of k_t)."""

import numpy as np

import jaxmbd


def _block(friction):
    b = jaxmbd.ModelBuilder(gravity=(0.0, -9.81))
    b.body("block", 1.0, 0.01, (0.0, 0.05, 0.0), (0.3, 0.0, 0.0))
    b.ground_contact("block", (0.0, -0.05), 0.01, 1e5, mu=0.5, smoothing=0.02, friction=friction, tangential_stiffness=2e3, name="floor")
    return b.build()


def test_each_law_writes_its_own_term_only():
    for friction, own, other in (("tanh", "smoothing = 0.02", "tangential_stiffness"), ("bristle", "tangential_stiffness = 2000.0", "smoothing")):
        model = _block(friction)
        text = jaxmbd.dump_model(model)
        assert own in text and other not in text, friction
        contact, loaded = model.forces[0], jaxmbd.loads_model(text).forces[0]
        for field in ("stiffness", "exponent", "damping", "mu", "point", "radius", "ground_height", "approach_velocity", own.split()[0]):
            np.testing.assert_array_equal(getattr(loaded, field), getattr(contact, field), err_msg=f"{friction} {field}")
        assert loaded.friction == friction and float(getattr(loaded, other)) != float(getattr(contact, other))
        assert jaxmbd.dump_model(jaxmbd.loads_model(text)) == text
    assert float(jaxmbd.loads_model(jaxmbd.dump_model(_block("tanh"))).forces[0].tangential_stiffness) == 1e4  # the builder's default
