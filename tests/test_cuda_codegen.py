"""Every kernel module compiles for a GPU (sm_90, through NVRTC), even on a machine without one.

The modules are found, not listed: a new file under kernels/ with a kernel in it is compiled here without
anyone remembering to add it. The artifacts go to Warp's kernel cache, keyed by each module's hash like its CPU
builds: a module is compiled again only when its code (or a module it uses) changed, so a second run of the
suite skips the NVRTC time (1 to 4 minutes on a 2-core machine) of the modules nobody touched.
"""

import importlib
import pkgutil

import pytest
import warp as wp

import warp_cloth.kernels as kernel_package


def _kernel_modules() -> list:
    modules = [importlib.import_module(f"{kernel_package.__name__}.{info.name}")
               for info in pkgutil.iter_modules(kernel_package.__path__)]
    # Warp's own registry: it also holds the kernels a module's factories build at import
    return [m for m in modules if wp.get_module(m.__name__).kernels]


KERNEL_MODULES = _kernel_modules()


def test_the_kernel_modules_are_found():
    names = {m.__name__.rsplit(".", 1)[-1] for m in KERNEL_MODULES}
    # a few that must be there whatever else is added: the lattice pass, the hash, the tape's step
    assert {"integrate", "hashing", "diff_step", "strain_limit", "camera"} <= names


@pytest.mark.parametrize("module", KERNEL_MODULES, ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_kernel_module_compiles_for_cuda(module):
    paths = wp.compile_aot_module(module, arch=90)
    assert paths and all(path.stat().st_size > 0 for path in paths)
