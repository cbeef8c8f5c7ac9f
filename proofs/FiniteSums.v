(** * Finite sums and norms over vectors [nat -> R] indexed by [0 .. n-1].

    A vector of length [n] is a function [v : nat -> R]; only the entries [v 0 .. v (n-1)] matter.
    Everything here is elementary; it is the vocabulary shared by the other files of [proofs/]. *)

From Coq Require Import Reals Lra Lia.
Open Scope R_scope.

(** [sum n f] = f 0 + ... + f (n-1). *)
Fixpoint sum (n : nat) (f : nat -> R) : R :=
  match n with
  | O => 0
  | S k => sum k f + f k
  end.

Definition dot (n : nat) (u v : nat -> R) : R := sum n (fun i => u i * v i).
Definition norm1 (n : nat) (v : nat -> R) : R := sum n (fun i => Rabs (v i)).
Definition norm2 (n : nat) (v : nat -> R) : R := sqrt (dot n v v).
Definition vsub (u v : nat -> R) : nat -> R := fun i => u i - v i.

(** [||w||_inf <= 1], written entrywise. *)
Definition in_linf_ball (n : nat) (w : nat -> R) : Prop :=
  forall i, (i < n)%nat -> Rabs (w i) <= 1.

(** Sign with [sgn 0 = 1]; any value in [-1, 1] at 0 would do. *)
Definition sgn (x : R) : R := if Rle_dec 0 x then 1 else -1.

(** ** Linearity and order *)

Lemma sum_ext : forall n f g, (forall i, (i < n)%nat -> f i = g i) -> sum n f = sum n g.
Proof.
  induction n as [|n IH]; intros f g H; simpl; [reflexivity|].
  rewrite (IH f g) by (intros; apply H; lia). rewrite (H n) by lia. reflexivity.
Qed.

Lemma sum_zero : forall n, sum n (fun _ => 0) = 0.
Proof. induction n as [|n IH]; simpl; [reflexivity|]. rewrite IH. ring. Qed.

Lemma sum_plus : forall n f g, sum n (fun i => f i + g i) = sum n f + sum n g.
Proof. induction n as [|n IH]; intros f g; simpl; [ring|]. rewrite IH. ring. Qed.

Lemma sum_minus : forall n f g, sum n (fun i => f i - g i) = sum n f - sum n g.
Proof. induction n as [|n IH]; intros f g; simpl; [ring|]. rewrite IH. ring. Qed.

Lemma sum_scal_l : forall n c f, sum n (fun i => c * f i) = c * sum n f.
Proof. induction n as [|n IH]; intros c f; simpl; [ring|]. rewrite IH. ring. Qed.

Lemma sum_scal_r : forall n c f, sum n (fun i => f i * c) = sum n f * c.
Proof. induction n as [|n IH]; intros c f; simpl; [ring|]. rewrite IH. ring. Qed.

Lemma sum_opp : forall n f, sum n (fun i => - f i) = - sum n f.
Proof. induction n as [|n IH]; intros f; simpl; [ring|]. rewrite IH. ring. Qed.

Lemma sum_le : forall n f g, (forall i, (i < n)%nat -> f i <= g i) -> sum n f <= sum n g.
Proof.
  induction n as [|n IH]; intros f g H; simpl; [lra|].
  assert (sum n f <= sum n g) by (apply IH; intros; apply H; lia).
  assert (f n <= g n) by (apply H; lia). lra.
Qed.

Lemma sum_nonneg : forall n f, (forall i, (i < n)%nat -> 0 <= f i) -> 0 <= sum n f.
Proof.
  intros n f H. rewrite <- (sum_zero n). apply sum_le. exact H.
Qed.

Lemma sum_abs : forall n f, Rabs (sum n f) <= sum n (fun i => Rabs (f i)).
Proof.
  induction n as [|n IH]; intros f; simpl.
  - rewrite Rabs_R0. lra.
  - eapply Rle_trans; [apply Rabs_triang|]. specialize (IH f). lra.
Qed.

(** Exchanging the order of a double finite sum. *)
Lemma sum_swap : forall n m (f : nat -> nat -> R),
  sum n (fun i => sum m (fun j => f i j)) = sum m (fun j => sum n (fun i => f i j)).
Proof.
  induction n as [|n IH]; intros m f; simpl.
  - symmetry. apply sum_zero.
  - rewrite IH. rewrite <- sum_plus. reflexivity.
Qed.

(** One term of a nonnegative sum is at most the sum. *)
Lemma sum_term_le : forall n f k, (forall i, (i < n)%nat -> 0 <= f i) -> (k < n)%nat -> f k <= sum n f.
Proof.
  induction n as [|n IH]; intros f k H Hk; [lia|]. simpl.
  destruct (Nat.eq_dec k n) as [->|Hne].
  - assert (0 <= sum n f) by (apply sum_nonneg; intros; apply H; lia). lra.
  - assert (f k <= sum n f) by (apply IH; [intros; apply H; lia | lia]).
    assert (0 <= f n) by (apply H; lia). lra.
Qed.

(** A nonnegative sum is zero only if every term is. *)
Lemma sum_nonneg_eq_0 : forall n f, (forall i, (i < n)%nat -> 0 <= f i) -> sum n f = 0 ->
  forall k, (k < n)%nat -> f k = 0.
Proof.
  intros n f H H0 k Hk.
  assert (f k <= sum n f) by (apply sum_term_le; assumption).
  assert (0 <= f k) by (apply H; exact Hk). lra.
Qed.

(** ** Norms *)

Lemma norm1_nonneg : forall n v, 0 <= norm1 n v.
Proof. intros n v. apply sum_nonneg. intros. apply Rabs_pos. Qed.

Lemma norm1_sym : forall n u v, norm1 n (vsub u v) = norm1 n (vsub v u).
Proof.
  intros n u v. unfold norm1, vsub. apply sum_ext. intros i _.
  rewrite <- Rabs_Ropp. f_equal. ring.
Qed.

(** Triangle inequality for the l1 distance. *)
Lemma norm1_triangle : forall n u v w,
  norm1 n (vsub u w) <= norm1 n (vsub u v) + norm1 n (vsub v w).
Proof.
  intros n u v w. unfold norm1, vsub. rewrite <- sum_plus. apply sum_le. intros i _.
  replace (u i - w i) with ((u i - v i) + (v i - w i)) by ring. apply Rabs_triang.
Qed.

Lemma dot_sub_r : forall n w u v, dot n w (vsub u v) = dot n w u - dot n w v.
Proof.
  intros n w u v. unfold dot, vsub. rewrite <- sum_minus. apply sum_ext. intros. ring.
Qed.

Lemma dot_sub_l : forall n u v w, dot n (vsub u v) w = dot n u w - dot n v w.
Proof.
  intros n u v w. unfold dot, vsub. rewrite <- sum_minus. apply sum_ext. intros. ring.
Qed.

Lemma dot_comm : forall n u v, dot n u v = dot n v u.
Proof. intros n u v. unfold dot. apply sum_ext. intros. ring. Qed.

Lemma sgn_mul_self : forall x, sgn x * x = Rabs x.
Proof.
  intros x. unfold sgn, Rabs. destruct (Rle_dec 0 x); destruct (Rcase_abs x); lra.
Qed.

Lemma sgn_abs_le_1 : forall x, Rabs (sgn x) <= 1.
Proof.
  intros x. unfold sgn. destruct (Rle_dec 0 x).
  - rewrite Rabs_R1. lra.
  - unfold Rabs. destruct (Rcase_abs (-1)); lra.
Qed.
