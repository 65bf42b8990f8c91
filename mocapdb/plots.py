"""PNG plots of stored motion strings and pose histograms (matplotlib, no screen needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocapdb.errors import MocapdbError


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, out) -> None:
    try:
        fig.savefig(out, dpi=110)
    except OSError as e:
        raise MocapdbError(f"cannot write {out}: {e.strerror or e}") from e
    finally:
        plt.close(fig)


def plot_strings(corpus, clip_id: str, codebook_id: str, levels, out) -> Path:
    """One row per level: the codeword held over each frame run, as colour bands."""
    out = corpus.check_output(out)
    rows = corpus.q.plots.clip_strings(clip_id=clip_id, codebook_id=codebook_id)
    rows = [r for r in rows if levels is None or r[0] in levels]
    if not rows:
        raise MocapdbError(
            f"no motion strings of clip {clip_id!r} with codebook {codebook_id!r}"
            " (run `mocapdb encode` first)"
        )
    plt = _pyplot()
    fig, axes = plt.subplots(
        len(rows), 1, figsize=(11, 0.55 * len(rows) + 1.2), sharex=True, squeeze=False
    )
    cmap = plt.get_cmap("tab20")
    for ax, (level, symbols, starts, lengths) in zip(axes[:, 0], rows, strict=True):
        colours = [cmap((s * 7919) % 20) for s in symbols]  # neighbouring codes differ
        ax.broken_barh(list(zip(starts, lengths, strict=True)), (0, 1), facecolors=colours)
        ax.set_yticks([0.5], [f"L{level}: {len(symbols)}"])
        ax.set_ylim(0, 1)
        for side in ("top", "right", "left"):
            ax.spines[side].set_visible(False)
    n_frames = rows[-1][2][-1] + rows[-1][3][-1] - 1
    axes[-1, 0].set_xlim(1, n_frames + 1)
    axes[-1, 0].set_xlabel("frame")
    fig.suptitle(f"{clip_id}: motion strings ({codebook_id}); label = level: symbols")
    fig.tight_layout()
    _save(plt, fig, out)
    return Path(out)


def plot_histograms(corpus, clip_id: str, codebook_id: str, level: int, out) -> Path:
    """One panel per body part: the share of frames on each codeword of ``level``."""
    out = corpus.check_output(out)
    rows = corpus.q.plots.clip_histograms(clip_id=clip_id, codebook_id=codebook_id, level=level)
    if not rows:
        raise MocapdbError(
            f"no histograms of clip {clip_id!r} at level {level} with codebook "
            f"{codebook_id!r} (run `mocapdb encode` first)"
        )
    order = ["full", "torso", "rhand", "lhand", "rleg", "lleg"]
    parts = [p for p in order if any(r[0] == p for r in rows)]
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(parts), figsize=(3 * len(parts), 2.8), squeeze=False)
    for ax, part in zip(axes[0], parts, strict=True):
        hist = np.zeros(2**level)
        for p, code, freq in rows:
            if p == part:
                hist[code] = freq
        ax.bar(np.arange(hist.size), hist, width=1.0, color="#3b6ea8")
        ax.set_title(part)
        ax.set_xlabel(f"codeword (level {level})")
    axes[0, 0].set_ylabel("share of frames")
    fig.suptitle(f"{clip_id}: pose histograms ({codebook_id})")
    fig.tight_layout()
    _save(plt, fig, out)
    return Path(out)


def confusion_png(truth, pred, classes, path, title) -> Path:
    plt = _pyplot()
    k = len(classes)
    M = np.zeros((k, k), int)
    idx = {c: i for i, c in enumerate(classes)}
    for a, b in zip(truth, pred, strict=True):
        M[idx[a], idx[b]] += 1
    fig, ax = plt.subplots(figsize=(1.0 + 0.55 * k, 0.8 + 0.5 * k))
    ax.imshow(M, cmap="Blues")
    for i in range(k):
        for j in range(k):
            if M[i, j]:
                ax.text(
                    j,
                    i,
                    M[i, j],
                    ha="center",
                    va="center",
                    color="white" if M[i, j] > M.max() / 2 else "black",
                    fontsize=8,
                )
    ax.set_xticks(range(k), classes, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(k), classes, fontsize=7)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"{title} ({np.mean(truth == pred):.1%})")
    fig.tight_layout()
    _save(plt, fig, path)
    return Path(path)


def reliability_png(confidence, correct, path, title, n_bins: int = 10) -> Path:
    """Reliability diagram: the share of right labels against the mean confidence in
    equal-width confidence bins (on the diagonal: calibrated), clips per bin below."""
    from mocapdb.models.calibration import expected_calibration_error, reliability

    plt = _pyplot()
    edges, count, mean_p, acc = reliability(confidence, correct, n_bins)
    fig, (ax, hist) = plt.subplots(
        2, 1, figsize=(4.6, 5.2), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    width = edges[1] - edges[0]
    used = count > 0
    ax.plot([0, 1], [0, 1], color="#999999", lw=1, ls="--", label="calibrated")
    ax.bar(
        edges[:-1][used],
        acc[used],
        width=width,
        align="edge",
        color="#3b6ea8",
        edgecolor="white",
        label="share right",
    )
    ax.plot(mean_p[used], acc[used], "o", color="#c0392b", ms=4, label="mean confidence")
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("share of labels right")
    ax.legend(loc="upper left", fontsize=7)
    ece = expected_calibration_error(confidence, correct, n_bins) if len(count) else float("nan")
    ax.set_title(f"{title}\nECE {ece:.3f} over {int(count.sum())} clips", fontsize=9)
    hist.bar(edges[:-1], count, width=width, align="edge", color="#7f8c8d", edgecolor="white")
    hist.set_yscale("log" if count.max() > 50 else "linear")
    hist.set_xlim(0, 1)
    hist.set_xlabel("confidence")
    hist.set_ylabel("clips")
    fig.tight_layout()
    _save(plt, fig, path)
    return Path(path)
