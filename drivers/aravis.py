"""Aravis (the vendor-neutral GenICam library) through PyGObject, loaded on first use: the
optional `genicam` extra. Also the two things GObject introspection does badly here, done
through ctypes on the same library: a buffer's bytes (introspection copies them into a list
of ints) and the fake camera's fill callback (its introspection scope frees the closure)."""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from typing import Any

from drivers.camera import CameraError

INSTALL_HINT = (
    "GenICam cameras need Aravis: apt-get install gir1.2-aravis-0.8 libgirepository1.0-dev libcairo2-dev pkg-config,"
    " then pip install '.[genicam]' (docs/hardware.md)"
)


@functools.cache
def aravis() -> Any:
    """The Aravis 0.8 module, or a CameraError that says how to install it."""
    try:
        import gi

        gi.require_version("Aravis", "0.8")
        from gi.repository import Aravis
    except (ImportError, ValueError) as error:
        raise CameraError(f"{INSTALL_HINT} ({error})") from None
    return Aravis


def device_error() -> type[Exception]:
    """What Aravis raises when a device does not answer (GLib's error)."""
    aravis()
    from gi.repository import GLib

    return GLib.Error


@functools.cache
def _library() -> ctypes.CDLL:
    name = ctypes.util.find_library("aravis-0.8") or "libaravis-0.8.so.0"
    library = ctypes.CDLL(name)
    library.arv_buffer_get_data.restype = ctypes.c_void_p
    library.arv_buffer_get_data.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_size_t)]
    for dimension in ("width", "height", "x", "y"):
        function = getattr(library, f"arv_buffer_get_image_{dimension}")
        function.restype, function.argtypes = ctypes.c_int, [ctypes.c_void_p]
    library.arv_buffer_get_timestamp.restype, library.arv_buffer_get_timestamp.argtypes = ctypes.c_uint64, [ctypes.c_void_p]
    library.arv_buffer_set_timestamp.restype = None
    library.arv_buffer_set_timestamp.argtypes = [ctypes.c_void_p, ctypes.c_uint64]
    library.arv_fake_camera_set_fill_pattern.restype = None
    library.arv_fake_camera_set_fill_pattern.argtypes = [ctypes.c_void_p, FILL_CALLBACK, ctypes.c_void_p, ctypes.c_void_p]
    return library


# ArvFakeCameraFillPattern: (ArvBuffer *, void *data, guint32 exposure_us, guint32 gain, ArvPixelFormat)
FILL_CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_uint32)


def gobject_pointer(instance: Any) -> int:
    capsule_pointer = ctypes.pythonapi.PyCapsule_GetPointer
    capsule_pointer.restype, capsule_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return int(capsule_pointer(instance.__gpointer__, None))


def buffer_bytes(buffer_pointer: int, size: int | None = None) -> memoryview:
    """The buffer's memory, in place: ``size`` bytes, or as many as it received."""
    received = ctypes.c_size_t()
    address = _library().arv_buffer_get_data(buffer_pointer, ctypes.byref(received))
    if not address:
        raise CameraError("an Aravis buffer without memory")
    return memoryview((ctypes.c_uint8 * (received.value if size is None else size)).from_address(address)).cast("B")


def buffer_region(buffer_pointer: int) -> tuple[int, int, int, int]:
    """(x, y, width, height) the buffer's image is for."""
    library = _library()
    return (
        library.arv_buffer_get_image_x(buffer_pointer),
        library.arv_buffer_get_image_y(buffer_pointer),
        library.arv_buffer_get_image_width(buffer_pointer),
        library.arv_buffer_get_image_height(buffer_pointer),
    )


def shift_buffer_timestamp(buffer_pointer: int, shift_ns: int) -> None:
    """Move the device timestamp a (fake) camera gave the buffer by ``shift_ns``."""
    library = _library()
    library.arv_buffer_set_timestamp(buffer_pointer, library.arv_buffer_get_timestamp(buffer_pointer) + shift_ns)


def set_fill_callback(fake_camera: Any, callback: Any) -> None:
    """Make Aravis's fake camera fill its frames with ``callback`` (a FILL_CALLBACK the caller
    keeps alive as long as the camera runs)."""
    _library().arv_fake_camera_set_fill_pattern(gobject_pointer(fake_camera), callback, None, None)
