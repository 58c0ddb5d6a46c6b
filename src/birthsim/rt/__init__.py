"""The real-time layer: the hardware control loop, the simulated rig and what they share.

=================  ==============================================================
module             its one job
=================  ==============================================================
``config``         every number of this layer, named, with unit and source
``protocol``       the UDP wire format between the loop and an I/O target
``rig_io``         the rig interface and its backends (``udp``, ``sim``)
``rigsim``         the simulated rig: plant, spool lag, sensor models, forces
``estimator``      tracker pose + pressures -> the controller's ``meas``
``moves``          C^3 reference moves (position and pneumatic stiffness)
``safety``         fault kinds, the loop's supervisor, the rig's guard
``command``        the loop's JSON command channel (live retuning)
``timing``         absolute-deadline ticks, overruns, RT setup, percentiles
``control_loop``   the control loop (``python -m birthsim.loop``)
``rig_server``     the rig process (``python -m birthsim.rig``)
``analysis``       plateau stiffness (eq. B.1) from a rig log
``ticklog``        the loop's and the rig's tick logs: writer, readers, .npz
=================  ==============================================================
"""
