"""An offscreen OpenGL context for MuJoCo's Renderer: ``$MUJOCO_GL`` when the user set it, else
EGL (Mesa's llvmpipe on a machine without a GPU) and then OSMesa; neither working is one
:class:`~forecast.errors.UserError` naming the system packages to install."""

from __future__ import annotations

import os
import sys

import mujoco

from forecast.errors import UserError

_GL_PACKAGES = {
    "egl": "Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0; "
    "Fedora: dnf install mesa-libEGL)",
    "osmesa": "OSMesa (Debian/Ubuntu: apt-get install libosmesa6; Fedora: dnf install "
    "mesa-libOSMesa)",
    "glfw": "a display for GLFW (for offscreen rendering leave MUJOCO_GL unset or set it to egl)",
}
_working_backend: str | None = None


def _gl_class(backend: str) -> type:
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise UserError(f"MUJOCO_GL={backend!r}: rendering supports egl, osmesa or glfw")
    return GLContext


def _forget_pyopengl() -> None:
    """Let PyOpenGL choose its platform again: it fixes one (from PYOPENGL_PLATFORM, which
    MuJoCo's EGL module sets) on first import, and an OSMesa context cannot be made on it."""
    for name in list(sys.modules):
        if name == "OpenGL" or name.startswith(("OpenGL.", "mujoco.egl", "mujoco.osmesa")):
            del sys.modules[name]


def open_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An offscreen Renderer on the first backend that works: ``$MUJOCO_GL`` when the user set
    it, else EGL and then OSMesa."""
    global _working_backend
    user_gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if _working_backend:
        backends = [_working_backend]
    elif user_gl:
        backends = [user_gl]
    else:
        backends = ["egl", "osmesa"]
        os.environ["MUJOCO_GL"] = "egl"  # so that child processes and later imports agree
    user_platform = "PYOPENGL_PLATFORM" in os.environ
    # The Renderer takes its context class from this module at construction time; MuJoCo
    # picks it when it is first imported, from MUJOCO_GL, which may have been unset then.
    gl_module = sys.modules[mujoco.Renderer.__module__].gl_context
    failures = []
    for backend in backends:
        try:
            cls = _gl_class(backend)
            if getattr(gl_module, "GLContext", None) is not cls:
                gl_module.GLContext = cls
            renderer = mujoco.Renderer(model, height, width)
        except UserError:
            raise
        except Exception as exc:  # each backend fails in its own way (ImportError, FatalError...)
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
            failures.append(f"{backend}: {reason}")
            if not user_platform and backend == "egl" and "osmesa" in backends:
                _forget_pyopengl()
                os.environ["PYOPENGL_PLATFORM"] = "osmesa"
                os.environ["MUJOCO_GL"] = "osmesa"
            continue
        _working_backend = backend
        return renderer
    needs = "; or ".join(_GL_PACKAGES.get(b, b) for b in backends)
    raise UserError(
        f"cannot open an offscreen OpenGL context ({'; '.join(failures)}); install {needs}"
    )
