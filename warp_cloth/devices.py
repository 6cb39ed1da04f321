"""Which device to simulate on: ``wc.default_device()`` is CUDA when a CUDA device is present, else the CPU."""

__all__ = ["default_device"]


def default_device() -> str:
    """The device name examples and scripts should pass as ``device=``: ``"cuda:0"`` when Warp finds a CUDA
    device, else ``"cpu"`` (a machine without a GPU, or with ``CUDA_VISIBLE_DEVICES=""``).

    Everything runs on either device; the CPU is single-threaded in Warp, so it suits small scenes and tests.
    """
    import warp as wp

    return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
