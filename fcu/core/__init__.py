"""Pure control laws: no sockets, clocks or globals. World frame NED, body frame FRD, SI units, quaternions w-x-y-z."""
