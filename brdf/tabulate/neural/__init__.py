"""Neural fits: the network and its input transform (:mod:`.network`), the shipped fits of
MERL materials (:mod:`.nbrdf`), training (:mod:`.fit`, PyTorch), ONNX files
(:mod:`.onnx_export`) and the model that runs them (:mod:`.onnx_model`)."""
