"""plan8_models: trains, exports and checks plan8's tokenizer (encoder) and world model.

One file per idea: `fsq` (the quantiser, bit-identical to plan8-core), `data` (simulator
datasets), `tokenizer` (MAE backbone + resampler), `world_model` (CDiT-style AdaLN
transformer), `train_tokenizer`, `train_world_model`, `export` (ONNX + int8), `planner`
(reference CEM + MaskGIT) and `pipeline` (the end-to-end command, smoke or full).
"""
