"""A physical test rig in the loop: actuator, load cell, compensation, envelope, batch loop.

The pure parts of the rig bridge and of the virtual rig (no ROS), shared by the nodes
``rig_bridge`` and ``virtual_rig``, the batch loop of :mod:`.loop` and ``panto rig``:
one step function, four users. The literature behind it: the hardware-in-the-loop rig
of Politecnico di Milano with a real-time modal catenary (Facchinetti, Gasparetto &
Bruni, Vehicle System Dynamics 51(4), 2013) and the impedance-controlled catenary
emulation of TU Wien / Siemens (Schirrer et al., Mechatronics 41, 2017).

Conventions: SI units, z up; the actuator position is the height of the contact-wire
segment as a displacement from the nominal contact-wire height (the ``wire/excitation``
coordinate); the load-cell force is positive when the panhead pushes the segment up.
"""
