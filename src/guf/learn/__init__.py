"""guf as a learning environment: Gymnasium tasks on the flapping fly (:mod:`guf.learn.env`), the batch of
flies they step in one compiled call (:mod:`guf.learn.batch`), the tasks as configs (:mod:`guf.learn.config`)
and a derivative-free learner (:mod:`guf.learn.ars`, ``guf learn``). See docs/learning.md."""
