"""Line actions to the machine's PLC over OPC UA and Modbus TCP, with a PLC simulator and SCADA state.

Modules
-------
actions   : the line-action types (air jet, product reject, line status) with idempotent ids
link      : the output link: sender thread, bounded queue, acknowledgements, reconnection, fail-safe
opcua     : OPC UA client transport and the simulator's server (``asyncua``)
modbus    : Modbus TCP client transport and the simulator's server (``pymodbus``)
simulator : the PLC simulator (encoder counter, actions executed at their counts, records)
loop      : the whole loop in simulation (the twin's belt, the protocol stack, the simulator)
scada     : supervisory state published as an OPC UA namespace (and Modbus input registers)
cli       : ``foodvision plc simulate`` and the ``--plc URI`` option

The protocol stacks are optional dependencies (``pip install 'foodvision[plc]'``),
imported only when a link or a server is made.  See ``docs/plc.md``.
"""
