"""Sweep the retention radius and plot the width of the certified box of gains."""

import sys

from matplotlib.figure import Figure

import mavquad

radii_rad_s = [0.1, 0.2]
widths_pct = []
for radius in radii_rad_s:
    design = mavquad.make_design(plant="ideal", radius=radius, samples=200)
    widths_pct.append(100 * design.uniform_half_width)
    print(f"radius {radius:g} rad/s: certified +-{widths_pct[-1]:.2f} % of every gain")

fig = Figure(figsize=(5, 3.5))
ax = fig.add_subplot()
ax.plot(radii_rad_s, widths_pct, "o-")
ax.set_xlabel("retention radius (rad/s)")
ax.set_ylabel("certified box half-width (%)")
out = sys.argv[1] if len(sys.argv) > 1 else "box_width.png"
fig.savefig(out, dpi=100)
print(f"plot written to {out}")
