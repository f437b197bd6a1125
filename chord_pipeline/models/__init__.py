"""The networks and their checkpoints: the LEGO-conditioned UNet (`lego_unet`), the configs of the published model
(`configs`), reading the official `chord_v1.safetensors` layout (`official_checkpoint`, `loading_official`) and the
cache of its prompt embeddings (`prompt_cache`)."""
