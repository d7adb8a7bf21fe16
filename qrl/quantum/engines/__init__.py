"""Circuit engines, one file each (pairs, blocks, heisenberg with its unitary and qubitwise
helpers, host with its FFI handlers and numba kernels); registry.py is the table of what each
supports and of the defaults "auto" resolves to; readouts.py builds the chosen one."""
