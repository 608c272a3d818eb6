#!/usr/bin/env python3
"""A second, independent physics judge: PyBullet's teleport-and-settle check on viz's placements.

For each episode (an MCAP file with meshes, contracts §1) and the viz report of it (`viz EP --report
R.json`), every sample's placement is judged by PyBullet, and the verdict is set beside our rapier
oracle's (`samples[].success` in the report). Nothing here is shared with the Rust oracle:
- the racks: each connected component of each anchor mesh as its convex hull (exact for our racks);
- the start check: the exact mug surface (a static triangle mesh) against the racks; deeper than
  `--penetration-mm` (5 mm, as the PyBullet check of ../shared/design/method.md) is a collision;
- the drop: the mug as a compound of thin convex prisms, one per surface triangle (the triangle and
  its copy 1.5 mm inward), which follows the exact surface (V-HACD, as in pybullet_data's own
  mug_col.obj, gave the same verdicts on the two scenes compared); released at the placement,
  2 s at 240 Hz under gravity, table plane at z = 0;
- success: at the end the mug touches a rack and neither touches the table nor rests on a base plate
  (a rack component whose top is below 5 cm), and it has not dropped more than 10 cm.

Usage (a venv with `pip install pybullet mcap numpy`):
  python benches/pybullet_judge.py EPISODE.mcap REPORT.json [EPISODE2.mcap REPORT2.json ...]
Prints one line per sample and an agreement table. Not a test: a measurement.
"""

import argparse
import json
import os
import sys
import tempfile

import numpy as np
import pybullet as pb
from mcap.reader import make_reader

FLOOR_LIKE_TOP_M = 0.05
DROP_LIMIT_M = 0.10


def read_meshes(path):
    action, anchor = [], []
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=["/action/mesh", "/anchor/mesh"]):
            m = json.loads(message.data)
            mesh = (np.asarray(m["vertices"], dtype=float), np.asarray(m["triangles"], dtype=int))
            (action if channel.topic == "/action/mesh" else anchor).append(mesh)
    if not action or not anchor:
        sys.exit(f"{path}: no /action/mesh or /anchor/mesh: PyBullet needs the meshes")
    return action, anchor


def components(vertices, triangles):
    parent = list(range(len(vertices)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in triangles:
        for u, v in ((a, b), (a, c)):
            ru, rv = find(u), find(v)
            if ru != rv:
                parent[max(ru, rv)] = min(ru, rv)
    groups = {}
    for t in triangles:
        groups.setdefault(find(t[0]), []).append(t)
    out = []
    for tris in groups.values():
        tris = np.asarray(tris)
        used = np.unique(tris)
        remap = {int(v): i for i, v in enumerate(used)}
        out.append((vertices[used], np.vectorize(remap.get)(tris)))
    return out


def volume_centroid(vertices, triangles):
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    if abs(v.sum()) < 1e-12:
        return vertices.mean(axis=0)
    return (v[:, None] * (a + b + c) / 4.0).sum(axis=0) / v.sum()


def write_prisms(path, vertices, triangles, thickness_m):
    """One OBJ object per triangle: the triangle and its copy `thickness_m` inward (outward
    normals), each a convex piece of PyBullet's compound."""
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    area2 = np.linalg.norm(n, axis=1)
    keep = area2 > 1e-12
    n = n[keep] / area2[keep, None]
    a, b, c = a[keep], b[keep], c[keep]
    with open(path, "w") as f:
        for i in range(len(a)):
            f.write(f"o piece{i}\n")
            for p in (a[i], b[i], c[i], a[i] - thickness_m * n[i], b[i] - thickness_m * n[i], c[i] - thickness_m * n[i]):
                f.write(f"v {p[0]:.7f} {p[1]:.7f} {p[2]:.7f}\n")
            base = 6 * i + 1
            for t in ((0, 1, 2), (3, 5, 4), (0, 3, 4), (0, 4, 1), (1, 4, 5), (1, 5, 2), (2, 5, 3), (2, 3, 0)):
                f.write(f"f {base + t[0]} {base + t[1]} {base + t[2]}\n")


def oriented(vertices, triangles):
    """Each connected component wound outward (positive enclosed volume)."""
    out_v, out_t, offset = [], [], 0
    for v, t in components(vertices, triangles):
        a, b, c = (v[t[:, k]] for k in range(3))
        if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
            t = t[:, [0, 2, 1]]
        out_v.append(v)
        out_t.append(t + offset)
        offset += len(v)
    return np.concatenate(out_v), np.concatenate(out_t)


def write_obj(path, vertices, triangles):
    with open(path, "w") as f:
        for p in vertices:
            f.write(f"v {p[0]:.7f} {p[1]:.7f} {p[2]:.7f}\n")
        for t in triangles:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def quat_from_matrix(r):
    # (x, y, z, w), PyBullet's order.
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0
    x = np.copysign(x, r[2, 1] - r[1, 2])
    y = np.copysign(y, r[0, 2] - r[2, 0])
    z = np.copysign(z, r[1, 0] - r[0, 1])
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


class Judge:
    def __init__(self, action, anchor, workdir, penetration_m, damping, tag):
        self.penetration_m = penetration_m
        self.damping = damping
        verts = np.concatenate([v for v, _ in action])
        offset = 0
        tris = []
        for v, t in action:
            tris.append(t + offset)
            offset += len(v)
        tris = np.concatenate(tris)
        verts, tris = oriented(verts, tris)
        self.com = volume_centroid(verts, tris)
        local = verts - self.com
        self.exact_obj = os.path.join(workdir, f"mug{tag}_exact.obj")
        write_obj(self.exact_obj, local, tris)
        self.pieces_obj = os.path.join(workdir, f"mug{tag}_pieces.obj")
        write_prisms(self.pieces_obj, local, tris, 0.0015)
        self.racks = []  # (shape vertices, indices, floor_like, rack index)
        for rack, (v, t) in enumerate(anchor):
            for cv, ct in components(v, t):
                self.racks.append((cv, cv[:, 2].max() < FLOOR_LIKE_TOP_M, rack))

    def world(self):
        pb.resetSimulation()
        pb.setGravity(0, 0, -9.81)
        pb.setTimeStep(1.0 / 240.0)
        floor = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE))
        pb.changeDynamics(floor, -1, lateralFriction=0.5)
        bodies = []
        for cv, floor_like, rack in self.racks:
            shape = pb.createCollisionShape(pb.GEOM_MESH, vertices=cv.tolist())
            body = pb.createMultiBody(0, shape)
            pb.changeDynamics(body, -1, lateralFriction=0.5)
            bodies.append((body, floor_like, rack))
        return floor, bodies

    def check(self, placed_from_observed):
        t = np.asarray(placed_from_observed, dtype=float)
        rotation, translation = t[:3, :3], t[:3, 3]
        position = rotation @ self.com + translation
        orientation = quat_from_matrix(rotation)
        floor, racks = self.world()
        # The start: the exact surface against the racks.
        exact = pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_MESH, fileName=self.exact_obj, flags=pb.GEOM_FORCE_CONCAVE_TRIMESH),
            basePosition=position.tolist(),
            baseOrientation=orientation.tolist(),
        )
        depth = 0.0
        for body, _, _ in racks:
            for c in pb.getClosestPoints(exact, body, 0.0):
                depth = max(depth, -c[8])
        pb.removeBody(exact)
        if depth > self.penetration_m:
            return False, f"collision ({depth * 1e3:.1f} mm)"
        mug = pb.createMultiBody(
            1.0,
            pb.createCollisionShape(pb.GEOM_MESH, fileName=self.pieces_obj),
            basePosition=position.tolist(),
            baseOrientation=orientation.tolist(),
        )
        pb.changeDynamics(mug, -1, lateralFriction=0.5, linearDamping=self.damping, angularDamping=self.damping)
        for _ in range(480):
            pb.stepSimulation()
        end, _ = pb.getBasePositionAndOrientation(mug)
        on_floor = bool(pb.getContactPoints(mug, floor))
        on_rack = False
        for body, floor_like, _ in racks:
            if pb.getContactPoints(mug, body):
                if floor_like:
                    on_floor = True
                else:
                    on_rack = True
        dropped = position[2] - end[2]
        if on_floor or not on_rack or dropped > DROP_LIMIT_M:
            return False, f"fell (rack contact {on_rack}, table {on_floor}, dropped {dropped * 100:.1f} cm)"
        return True, "hangs"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pairs", nargs="+", help="EPISODE.mcap REPORT.json, repeated")
    ap.add_argument("--penetration-mm", type=float, default=5.0)
    ap.add_argument("--damping", type=float, default=5.0, help="linear and angular damping of the mug")
    args = ap.parse_args()
    if len(args.pairs) % 2:
        sys.exit("give EPISODE.mcap REPORT.json pairs")
    pb.connect(pb.DIRECT)
    table = {(True, True): 0, (True, False): 0, (False, True): 0, (False, False): 0}
    firsts = {"ours": 0, "pybullet": 0, "n": 0}
    with tempfile.TemporaryDirectory() as workdir:
        for tag, (episode, report) in enumerate(zip(args.pairs[::2], args.pairs[1::2])):
            action, anchor = read_meshes(episode)
            # PyBullet caches meshes by file name: each episode's mug gets its own files.
            judge = Judge(action, anchor, workdir, args.penetration_mm / 1e3, args.damping, tag)
            samples = json.load(open(report))["episodes"][0]["samples"]
            for s in samples:
                ours = s.get("success")
                if ours is None:
                    continue
                theirs, why = judge.check(s["transform"])
                table[(bool(ours), theirs)] += 1
                if s["index"] == 0:
                    firsts["n"] += 1
                    firsts["ours"] += bool(ours)
                    firsts["pybullet"] += theirs
                print(f"{os.path.basename(episode)} sample {s['index']:2d}: ours {'hangs' if ours else s.get('failure')}, pybullet {why}")
    n = sum(table.values())
    print(f"\n{n} placements: both hang {table[(True, True)]}, only ours {table[(True, False)]}, "
          f"only PyBullet {table[(False, True)]}, neither {table[(False, False)]}; "
          f"agreement {(table[(True, True)] + table[(False, False)]) / max(n, 1):.3f}")
    print(f"success share: ours {(table[(True, True)] + table[(True, False)]) / max(n, 1):.3f}, "
          f"PyBullet {(table[(True, True)] + table[(False, True)]) / max(n, 1):.3f}")
    print(f"first samples ({firsts['n']}): ours {firsts['ours']}, PyBullet {firsts['pybullet']}")


if __name__ == "__main__":
    main()
