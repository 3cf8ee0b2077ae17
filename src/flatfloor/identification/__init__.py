"""System identification: the platform and the floor, learnt from logs (``flatfloor
identify``): :mod:`~flatfloor.identification.data` reads what a recording holds,
:mod:`~flatfloor.identification.estimate` fits the equations of motion, and
:mod:`~flatfloor.identification.floor` holds the learnt height map."""
