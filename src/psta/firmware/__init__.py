"""psta's float32 C core (``firmware/core/``) from Python.

* :mod:`psta.firmware.core`: the host build of the core with the machine's C compiler
  (cached by :mod:`psta._native`) and its structs as :mod:`ctypes` mirrors;
* :mod:`psta.firmware.params`: the core's parameter struct from a built Python controller
  (the same design rule, :mod:`psta.controllers.design`), and the generator of the committed
  parameter presets (``python -m psta.firmware.params``);
* :mod:`psta.firmware.sil`: the core as psta controllers (``psta-c``, ``psmc-c``,
  ``psta-obs-c``), software in the loop.

This package sits beside :mod:`psta.controllers` in the layers: it imports laws, geometry,
vehicles and controllers, never scenarios or the simulator.
"""
