"""Plots of a closed-loop run in the style of the paper's figures (PNG, matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from toro_gym.metrics import Recorder  # noqa: E402


def plot_tracking(rec: Recorder, path: Path, title: str = "") -> None:
    """Paper Fig. 5: x and y of the feet, DCM and CoM over time, reference (dashed) vs actual."""
    t = rec.view("t")
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for ax, j, lab in zip(axes, (0, 1), ("x", "y")):
        ax.plot(t, rec.view("feet_ref")[:, 0, j], "--", color="tab:blue", lw=1)
        ax.plot(t, rec.view("feet")[:, 0, j], color="tab:blue", lw=1, label="left foot")
        ax.plot(t, rec.view("feet_ref")[:, 1, j], "--", color="tab:orange", lw=1)
        ax.plot(t, rec.view("feet")[:, 1, j], color="tab:orange", lw=1, label="right foot")
        ax.plot(t, rec.view("dcm_ref")[:, j], "--", color="tab:red", lw=1)
        ax.plot(t, rec.view("dcm")[:, j], color="tab:red", lw=1.2, label="DCM")
        ax.plot(t, rec.view("com_ref")[:, j], "--", color="k", lw=1)
        ax.plot(t, rec.view("com")[:, j], color="k", lw=1.2, label="CoM")
        ax.set_ylabel(f"{lab} [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", ncol=4, fontsize=8)
    axes[0].set_title(title + "  (dashed: reference, solid: actual)")
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_normal_force(rec: Recorder, path: Path, foot: int = 0, window: float = 0.4) -> None:
    """Paper Fig. 3: one foot's normal force around its first touchdown and its next lift-off,
    commanded (QP) and measured (ankle F/T)."""
    t, c = rec.view("t"), rec.view("contact")[:, foot]
    td = np.flatnonzero(~c[:-1] & c[1:]) + 1
    lo = np.flatnonzero(c[:-1] & ~c[1:]) + 1
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, events, name in ((axes[0], td, "touchdown"), (axes[1], lo, "lift-off")):
        if events.size == 0:
            ax.set_title(f"no {name}")
            continue
        k = events[0]
        sel = (t > t[k] - window) & (t < t[k] + window)
        ax.plot(t[sel], rec.view("f_grf")[sel, foot, 2], label="commanded f_z (QP)")
        ax.plot(t[sel], rec.view("fz_measured")[sel, foot], alpha=0.7, label="measured f_z (ankle F/T)")
        ax.axvline(t[k], color="k", ls=":", lw=1)
        ax.set_title(f"{('left', 'right')[foot]} foot {name} at {t[k]:.2f} s")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("normal force [N]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_stance_velocity(rec: Recorder, path: Path, foot: int = 0) -> None:
    """Paper Fig. 4: a foot's linear and angular velocity, stance phases shaded."""
    t = rec.view("t")
    tw = rec.view("foot_twist")[:, foot]
    c = rec.view("contact")[:, foot]
    fig, axes = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for ax, sl, unit in ((axes[0], slice(0, 3), "m/s"), (axes[1], slice(3, 6), "rad/s")):
        for j, lab in enumerate("xyz"):
            ax.plot(t, tw[:, sl][:, j], lw=1, label=lab)
        ax.fill_between(t, 0, 1, where=c, transform=ax.get_xaxis_transform(), color="0.9", zorder=-1)
        ax.set_ylabel(f"{'angular' if sl.start else 'linear'} [{unit}]")
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{('left', 'right')[foot]} foot velocity (shaded: in contact)")
    axes[0].legend(ncol=3, fontsize=8)
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_edge_contact(rec: Recorder, path: Path, foot: int = 1, before: float = 0.7,
                      after: float = 0.4) -> None:
    """Edge contacts (paper Section II-B, Fig. 5a): around ``foot``'s first lift-off after a double
    support between steps, its measured CoP along the sole (ankle F/T) moving to the front edge and its
    pitch (kinematics) against the reference's pivot."""
    from toro_gym.constants import FOOT_LENGTH

    t, c = rec.view("t"), rec.view("contact")[:, foot]
    lo = np.flatnonzero(c[:-1] & ~c[1:]) + 1
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    if lo.size < 2:
        axes[0].set_title("no lift-off after a double support")
    else:
        k = lo[1]
        sel = (t > t[k] - before) & (t < t[k] + after)
        cop = np.where(c[sel], rec.view("foot_cop_x")[sel, foot], np.nan)
        axes[0].plot(t[sel], cop * 100, label="measured CoP x (ankle F/T)")
        axes[0].axhline(FOOT_LENGTH / 2 * 100, color="k", ls="--", lw=1, label="front edge")
        axes[0].axhline(-FOOT_LENGTH / 2 * 100, color="k", ls=":", lw=1, label="heel")
        axes[0].set_ylabel("CoP along the sole [cm]")
        axes[1].plot(t[sel], np.degrees(rec.view("foot_pitch")[sel, foot]), label="pitch (kinematics)")
        axes[1].plot(t[sel], np.degrees(rec.view("foot_pitch_ref")[sel, foot]), ls="--", label="reference")
        axes[1].set_ylabel("sole pitch, toe down [deg]")
        for ax in axes:
            ax.axvline(t[k], color="r", ls=":", lw=1)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        axes[0].set_title(f"{('left', 'right')[foot]} foot: CoP shift, pivot, lift-off at {t[k]:.2f} s")
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
