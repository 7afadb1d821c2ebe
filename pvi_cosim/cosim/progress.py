"""The progress bar of a run: tqdm, shown only on runs longer than two seconds, or a caller's callback."""

from __future__ import annotations

from collections.abc import Callable


def progress_bar(progress: bool | Callable[[int, int], None], total: int) -> Callable[[int, int], None] | None:
    if callable(progress):
        return progress
    if not progress:
        return None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="step", unit_scale=True, delay=2.0, leave=False, dynamic_ncols=True)
    done = [0]

    def update(k: int, n: int) -> None:
        if k < 0:
            bar.close()
            return
        bar.update(k - done[0])
        done[0] = k

    return update
