"""Report section: the robot's parameters beside the paper's Table 1."""

from __future__ import annotations

from .. import paper

ORDER = 10
TITLE = "Robot parameters (paper Table 1)"


def build(ctx) -> str:
    r = ctx.robot
    rows = []
    for i, link in enumerate(r.links):
        ref = paper.TABLE1[i] if i < len(paper.TABLE1) else {}
        c = r.controller
        ours = [link.length, link.mass, link.inertia, c.kp[i], c.kd[i], c.ki[i], c.kfp[i], c.kfi[i]]
        keys = ["length", "mass", "inertia", "kp", "kd", "ki", "kfp", "kfi"]
        cells = [f"{v:.4g}" + ("" if not ref or abs(v - ref[k]) < 1e-12 else f" (paper {ref[k]:.4g})")
                 for v, k in zip(ours, keys)]
        rows.append([i + 1, *cells, f"{link.com:.3g}"])
    links = ctx.table(["link", "length l (m)", "mass m (kg)", "inertia I (kg m^2)", "Kp", "Kd", "Ki",
                       "Kfp", "Kfi", "com (fraction of l)"], rows,
                      "Links and gains; a value that differs from Table 1 shows the paper's in brackets")
    v = r.vehicle
    K, D = v.planar_matrices()
    pv = paper.VEHICLE
    veh = ctx.table(["quantity", "ours", "paper"], [
        ["vehicle mass (kg)", v.mass, pv["mass"]],
        ["vehicle inertia (kg m^2)", v.inertia, pv["inertia"]],
        ["stiffness x, y (N/m), theta (N m/rad)", ", ".join(f"{k:.4g}" for k in K.diagonal()), "2e5 all directions"],
        ["damping x, y (N s/m), theta (N m s/rad)", ", ".join(f"{d:.4g}" for d in D.diagonal()), "1e3 all directions"],
        ["suspension from", f"{len(v.wheels)} wheel elements (Eq. 1)" if v.wheels else "stiffness/damping at the CG",
         "CG values"],
        ["joint 1 mount in vehicle frame (m)", f"{v.mount[0]:.3g}, {v.mount[1]:.3g}", "not given"],
        ["CG height, footprint (m)", f"{v.cg_height:.3g}; [{v.footprint[0]:.3g}, {v.footprint[1]:.3g}]", "not given"],
        ["payload (kg)", r.payload.mass, pv["payload"]],
        ["gravity (m/s^2)", r.world.gravity, pv["gravity"]],
        ["control rate (Hz)", r.controller.sample_rate_hz, "not given"],
        ["nominal joints (deg)", ", ".join(f"{x:.1f}" for x in r.nominal_joints * 180 / 3.141592653589793),
         "not given"],
    ], "Vehicle, payload and choices the paper leaves open")
    return (f"<p>Robot <b>{ctx.esc(r.name)}</b> from {ctx.esc(ctx.robot_source or 'the built-in file')}: "
            f"{r.n} links on a {v.mass:g} kg vehicle, total mass {r.total_mass:g} kg.</p>{links}{veh}"
            "<p class='how'>Values are read from the robot file as loaded and validated by "
            "<code>linmodel.load_robot</code>; the paper's values are those printed in its Table 1 and text.</p>")
