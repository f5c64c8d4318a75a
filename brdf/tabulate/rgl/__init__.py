"""The RGL measured-material format (``.bsdf`` files of the EPFL RGL database, Dupuy and
Jakob 2018): the tensor file container (:mod:`.tensor`), the 2D warp of its tables
(:mod:`.warp`) and the BRDF it defines (:mod:`.model`)."""
