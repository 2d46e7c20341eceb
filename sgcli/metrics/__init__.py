"""Metrics: mIoU / FB-IoU accumulators, COCO AP via pycocotools, A_sem / A_semGR."""
