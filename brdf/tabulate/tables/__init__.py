"""Half-angle tables: the table itself (:mod:`.table`), its compiled lookup (:mod:`.lookup`),
baking any BRDF into one (:mod:`.bake`), and the file formats (MERL ``.binary``
:mod:`.merl`, OpenEXR :mod:`.exr`, chosen by :mod:`.io`)."""
