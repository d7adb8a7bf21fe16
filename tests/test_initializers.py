"""The flat-drawn glorot initializer returns Flax's own values, bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import linen as nn

from qrl.models.initializers import glorot_uniform


@pytest.mark.parametrize("shape", [(256, 32), (3, 5, 6), (8, 8, 4, 8),
                                   pytest.param((2, 3, 3, 16, 16), marks=pytest.mark.slow)])
def test_glorot_uniform_equals_flax(shape):
    key = jax.random.key(11)
    ours = np.asarray(glorot_uniform()(key, shape, jnp.float32))
    ref = np.asarray(nn.initializers.glorot_uniform()(key, shape, jnp.float32))
    assert ours.shape == shape and np.abs(ours).max() > 0
    np.testing.assert_array_equal(ours, ref)


def test_conv_encoder_init_equals_keras_glorot():
    from qrl.models.encoders import ConvEncoder

    obs = jnp.zeros((1, 10, 10, 2), jnp.float32)
    ours = ConvEncoder(n_outputs=6, convs=((4, 3, 1),)).init(jax.random.key(2), obs)
    keras = ConvEncoder(n_outputs=6, convs=((4, 3, 1),),
                        kernel_init=nn.initializers.glorot_uniform())
    ref = keras.init(jax.random.key(2), obs)
    jax.tree.map(np.testing.assert_array_equal, ours, ref)
