"""The one interface between the sampler (accel/sampler/fast.py) and a way of running its lowered core."""

from __future__ import annotations


class Backend:
    """A backend turns a lowered core (dense_core.DenseCore or taps_core.TapsCore) into the callable the sampler
    calls, (frames, noise, final_step) -> H. A new backend is one module with a subclass and one line in
    backends.BACKENDS."""

    lowerings: tuple[str, ...] = ("dense",)  # the lowerings it runs; the first is its default

    @classmethod
    def unavailable(cls) -> str | None:
        """Why it cannot run on this machine (backend='auto' then takes the next one), or None."""
        return None

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        """The callable for `batch` samples, ready for its first call (final_step: the one it is called with most)."""
        raise NotImplementedError
