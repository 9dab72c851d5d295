"""mvpdata: offline data pipelines for 3D multi-view pretraining for manipulation (3D-MVP).

Stages: build-objaverse / build-3dfront / build-scenes (-> point clouds), render-views (clouds ->
RVT ten-channel views), collect-demos (pybullet demonstrations), and their readers in
`mvpdata.store`. The data contract lives in `mvpdata.contract`.
"""

__version__ = "0.1.0"
