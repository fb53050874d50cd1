"""``--collision vhacd``: the object stands on the table where the cameras see it, and a damaged
cache entry is rebuilt rather than trusted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet
import trimesh
from pybullet_utils.bullet_client import BulletClient

from grasp_studio.simulation.perception import CameraRig, render_object_points
from grasp_studio.simulation.scene import (
    PhysicsConfig,
    add_object,
    add_table,
    quiet_stdout,
    vhacd_collision_model,
)


def test_a_vhacd_object_settles_in_view_and_a_damaged_entry_is_rebuilt(tmp_path: Path) -> None:
    mesh = trimesh.creation.box([0.05, 0.04, 0.10])
    mesh.apply_translation([0.0, 0.0, 0.05])
    with quiet_stdout():
        client = BulletClient(pybullet.DIRECT)
    try:
        client.setGravity(0.0, 0.0, -9.81)
        add_table(client, table_z=0.0, friction=0.8)
        model = vhacd_collision_model(mesh, client, cache_dir=tmp_path)
        assert model.hull_file is not None
        built = model.hull_file.read_bytes()
        body = add_object(
            client,
            mesh,
            model,
            mass=0.2,
            position=np.array([0.0, 0.0, 0.001]),
            yaw=0.3,
            physics=PhysicsConfig(),
            cache_dir=tmp_path,
        )
        for _ in range(240):
            client.stepSimulation()
        position, _ = client.getBasePositionAndOrientation(body.body_id)
        assert np.isfinite(position).all() and abs(position[2] - 0.05) < 0.01  # on the table
        points, _ = render_object_points(client, body.body_id, CameraRig(), table_z=0.0)
        assert len(points) > 100 and np.abs(points[:, 2] - 0.05).max() < 0.06

        for damage in (b"", b"garbage \x00\xff\n", b"v nan nan nan\nf 1 1 1\n"):
            model.hull_file.write_bytes(damage)
            again = vhacd_collision_model(mesh, client, cache_dir=tmp_path)
            assert again.hull_file == model.hull_file
            assert model.hull_file.read_bytes() == built  # rebuilt, the same pieces
    finally:
        client.disconnect()
