"""Block-sparse supernodal Cholesky factorisation of the reduced camera system."""

from raybundle.optim.linear.cholesky.block_cholesky import (
    ORDERINGS,
    BlockCholesky,
    BlockCholeskyOptions,
    OrderingCost,
)

__all__ = ["ORDERINGS", "BlockCholesky", "BlockCholeskyOptions", "OrderingCost"]
