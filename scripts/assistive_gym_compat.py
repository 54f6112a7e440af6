"""Make an Assistive Gym v1.0 source tree (commit fb799c3) run on stock PyPI pybullet, without Keras or ray.

    python scripts/assistive_gym_compat.py SRC_DIR

Edits SRC_DIR in place (give it a copy); running it twice changes nothing the second time. Each edit is checked:
if upstream's text is not found where it is expected, it stops with the file and the text it looked for.

Upstream was written against its authors' pybullet fork (git+https://github.com/Zackory/bullet3.git), which cannot be
built on current Pythons. Four things differ on stock pybullet, and one file is missing from some snapshots:

1. Module-level `from keras.models import load_model` (env.py, base_env.py) and `from ray... import` (the *_envs.py
   files) fail without TensorFlow/Keras and ray, which only the controllable-human (...Human-v1) envs and RLlib
   training use. Guarded: the import may fail, and then those features are off.
2. `p.createMultiBody(batchPositions=...)` returns the tuple of all ids on stock pybullet, the last id on the fork.
3. `p.createMultiBody(linkLowerLimits=..., linkUpperLimits=...)` is fork-only (the human's joint limits). Set here
   with `p.changeDynamics(jointLowerLimit=..., jointUpperLimit=...)` after creation, then `p.syncBodyInfo()`.
4. `p.setGravity(gx, gy, gz, body=b)`, per-body gravity (robot, human and tool float at 0 while the world has
   -9.81), is fork-only. Emulated by `stock_pybullet.py` (written below): before every `p.stepSimulation` of a
   client, each such body gets the force m (g_body - g_world) at the centre of mass of its base and of each link.
5. A URDF mesh that the tree lacks (`sawyer_pv/l4.DAE` in some snapshots) makes pybullet reject the whole URDF:
   pointed at the .STL of the same link where that exists.
"""

import pathlib
import re
import sys

GUARD = "# assistive_gym_compat:"  # every edited line carries this, so a second run finds its own work

STOCK_PYBULLET = '''"""Per-body gravity on stock pybullet (written by scripts/assistive_gym_compat.py of vlbirl).

The authors' pybullet fork has p.setGravity(gx, gy, gz, body=b). Stock pybullet has world gravity only, applied by
Bullet as m g at the centre of mass of a body's base and of each of its links. `set_body_gravity(b, g, client)`
records g for b; before each p.stepSimulation of that client, every recorded body gets m (g - g_world) at each
centre of mass, so it moves as under g. Bodies are forgotten at p.removeBody and a client's at p.resetSimulation and
p.disconnect."""

import pybullet as p

_bodies = {}  # client -> {body: (gravity, base mass, links with mass, their masses)}, masses read at set time
_stock = {}  # the stock functions that the wrappers below call


def set_body_gravity(body, gravity, client=0):
    if not _stock:
        _wrap_pybullet()
    links = [j for j in range(p.getNumJoints(body, physicsClientId=client))]
    masses = [p.getDynamicsInfo(body, j, physicsClientId=client)[0] for j in links]
    base_mass = p.getDynamicsInfo(body, -1, physicsClientId=client)[0]
    heavy = [(j, m) for j, m in zip(links, masses) if m > 0]
    _bodies.setdefault(client, {})[body] = (tuple(float(g) for g in gravity), base_mass, heavy)


def _push_gravity(client):
    if not _bodies.get(client):
        return
    params = p.getPhysicsEngineParameters(physicsClientId=client)
    world = (params["gravityAccelerationX"], params["gravityAccelerationY"], params["gravityAccelerationZ"])
    for body, (gravity, base_mass, heavy) in _bodies[client].items():
        dg = [g - w for g, w in zip(gravity, world)]
        if not any(dg):
            continue
        if base_mass > 0:
            com = p.getBasePositionAndOrientation(body, physicsClientId=client)[0]
            p.applyExternalForce(body, -1, [base_mass * d for d in dg], com, p.WORLD_FRAME, physicsClientId=client)
        if heavy:
            states = p.getLinkStates(body, [j for j, _ in heavy], physicsClientId=client)
            for (link, mass), state in zip(heavy, states):
                p.applyExternalForce(body, link, [mass * d for d in dg], state[0], p.WORLD_FRAME, physicsClientId=client)


def _wrap_pybullet():
    for name in ("stepSimulation", "resetSimulation", "removeBody", "disconnect"):
        _stock[name] = getattr(p, name)

    def stepSimulation(physicsClientId=0):
        _push_gravity(physicsClientId)
        return _stock["stepSimulation"](physicsClientId=physicsClientId)

    def resetSimulation(physicsClientId=0):
        _bodies.pop(physicsClientId, None)
        return _stock["resetSimulation"](physicsClientId=physicsClientId)

    def removeBody(bodyUniqueId, physicsClientId=0):
        _bodies.get(physicsClientId, {}).pop(bodyUniqueId, None)
        return _stock["removeBody"](bodyUniqueId, physicsClientId=physicsClientId)

    def disconnect(physicsClientId=0):
        _bodies.pop(physicsClientId, None)
        return _stock["disconnect"](physicsClientId=physicsClientId)

    p.stepSimulation, p.resetSimulation, p.removeBody, p.disconnect = stepSimulation, resetSimulation, removeBody, disconnect
'''


class CompatError(Exception):
    pass


def edit(path: pathlib.Path, tag: str, pattern: str, replacement: str, count: int | None = None) -> bool:
    """Replace a regex in a file, the replacement marked `# assistive_gym_compat: {tag}`; False if the file already
    carries that edit, an error if upstream's text is not there."""
    text = path.read_text()
    marker = f"{GUARD} {tag}"
    if marker in text:
        return False
    new, n = re.subn(pattern, replacement.replace("MARK", marker), text, flags=re.MULTILINE)
    if n == 0:
        raise CompatError(f"{path}: upstream text not found ({pattern!r}); is this Assistive Gym v1.0 (fb799c3)?")
    if count is not None and n != count:
        raise CompatError(f"{path}: expected {count} match(es) of {pattern!r}, found {n}")
    path.write_text(new)
    return True


def base_envs(envs: pathlib.Path) -> list[pathlib.Path]:
    """The tree's base env classes: env.py, and the older base_env.py where a tree still has it."""
    return [envs / name for name in ("env.py", "base_env.py") if (envs / name).exists()]


def guard_imports(envs: pathlib.Path) -> list[str]:
    """Edit 1: Keras and ray imported only where present."""
    done = []
    for path in base_envs(envs):
        keras = "try:\n    from keras.models import load_model\nexcept ImportError:  MARK (...Human-v1 envs only)\n"
        edit(path, "keras import", r"^from keras\.models import load_model$", keras + "    load_model = None", 1)
        edit(path, "keras use", r"= load_model\((.*)\)$", r"= load_model(\1) if load_model else None  MARK", 1)
        done.append(path.name)
    for path in sorted(envs.glob("*_envs.py")):
        edit(
            path,
            "ray import",
            r"^from ray\.rllib\.env\.multi_agent_env import MultiAgentEnv\nfrom ray\.tune\.registry import register_env$",
            "try:\n    from ray.rllib.env.multi_agent_env import MultiAgentEnv\n"
            "    from ray.tune.registry import register_env\n"
            "except ImportError:  MARK (RLlib's multi-agent envs only)\n"
            "    MultiAgentEnv, register_env = object, lambda name, creator: None",
            1,
        )
        done.append(path.name)
    return done


def batch_ids(envs: pathlib.Path) -> list[str]:
    """Edit 2: the last id of a batch of bodies."""
    paths = base_envs(envs)
    for path in paths:
        edit(
            path,
            "batch ids",
            r"^(\s*)(last_sphere_id = p\.createMultiBody\(.*batchPositions=.*\))$",
            r"\1\2\n\1last_sphere_id = last_sphere_id[-1] if isinstance(last_sphere_id, (tuple, list)) else "
            r"last_sphere_id  MARK",
            1,
        )
    return [path.name for path in paths]


def joint_limits(envs: pathlib.Path) -> list[str]:
    """Edit 3: the human's joint limits through changeDynamics."""
    edit(
        envs / "human_creation.py",
        "joint limits",
        r"^(\s*)(human = p\.createMultiBody\(.*)linkLowerLimits=linkLowerLimits, linkUpperLimits=linkUpperLimits, (.*)$",
        r"\1\2\3  MARK (set below)\n"
        r"\1for link, limits in enumerate(zip(linkLowerLimits, linkUpperLimits)):\n"
        r"\1    p.changeDynamics(human, link, jointLowerLimit=limits[0], jointUpperLimit=limits[1], physicsClientId=self.id)\n"
        r"\1p.syncBodyInfo(physicsClientId=self.id)",
        1,
    )
    return ["human_creation.py"]


def body_gravity(envs: pathlib.Path) -> list[str]:
    """Edit 4: per-body gravity through stock_pybullet.py."""
    (envs / "stock_pybullet.py").write_text(STOCK_PYBULLET)
    done = ["stock_pybullet.py"]
    for path in sorted(set(envs.rglob("*.py")) - {envs / "stock_pybullet.py"}):
        if re.search(r"p\.setGravity\([^)]*body=", path.read_text()):
            edit(
                path,
                "gravity",
                r"p\.setGravity\(([^)]*), body=([^,)]*), physicsClientId=([^)]*)\)",
                r"set_body_gravity(\2, (\1), \3)  MARK",
            )
            edit(
                path,
                "gravity import",
                r"^import pybullet as p$",
                "import pybullet as p\nfrom assistive_gym.envs.stock_pybullet import set_body_gravity  MARK",
                1,
            )
            done.append(str(path.relative_to(envs)))
    return done


def missing_meshes(envs: pathlib.Path) -> list[str]:
    """Edit 5: a missing .DAE visual mesh replaced by the link's .STL."""
    done = []
    for urdf in sorted((envs / "assets").rglob("*.urdf")):
        text = new = urdf.read_text()
        for ref in sorted(set(re.findall(r'filename="([^"]+\.(?:DAE|dae))"', text))):
            stl = ref.rsplit(".", 1)[0] + ".STL"
            if not (urdf.parent / ref).exists() and (urdf.parent / stl).exists():
                new = new.replace(f'filename="{ref}"', f'filename="{stl}"')
                done.append(f"{urdf.relative_to(envs)}: {ref} -> {stl}")
        if new != text:
            urdf.write_text(new)
    return done


def main(src: str) -> None:
    envs = pathlib.Path(src) / "assistive_gym" / "envs"
    if not (envs / "env.py").exists():
        sys.exit(f"error: {src} is not an Assistive Gym source tree (no assistive_gym/envs/env.py)")
    try:
        for what, step in (
            ("keras and ray imports guarded", guard_imports),
            ("batch ids", batch_ids),
            ("human joint limits", joint_limits),
            ("per-body gravity", body_gravity),
            ("missing meshes", missing_meshes),
        ):
            print(f"{what}: {', '.join(step(envs)) or 'none'}")
    except CompatError as e:
        sys.exit(f"error: {e}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python scripts/assistive_gym_compat.py SRC_DIR")
    main(sys.argv[1])
