# What the relative-attribute model computed for one frame, so that localization never decodes an
# image again. Written by relattr-viz on the /descriptors topic, stamped with the image's time. The
# channel's MCAP metadata names the model (model_name, model_sha256, feature_name, feature_dim,
# attribute_names, absolute_names).

std_msgs/Header header

# Per-image relative-attribute scores, one per attribute, in the order of the channel's
# attribute_names metadata (higher = stronger).
float32[] attribute_scores
# Absolute attributes of the image (scene-category probabilities), used by the absolute-attribute
# baselines.
float32[] absolute_attributes
# The feature vector the context-aware ranker needs: little-endian IEEE float16, feature_dim values.
uint8[] feature_f16
uint32 feature_dim
