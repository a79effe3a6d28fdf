"""Facts about UR robots and controllers, each written once and read by the emulator and the
controller alike (they meet only over TCP, as on a real cell): robot parameters, the controller
generations, ports, the wire tables and enumerations of every interface, safety rules."""
